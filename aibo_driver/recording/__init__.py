"""Recording every stream of a robot to MCAP (``writer``, ``aibo record``) and playing it back
behind the Robot API (``replay``, ``replay://FILE.mcap``); both encode and decode messages with
``messages`` (topics, schemas, codecs). Format: ``aibo_driver/RECORDING.md``."""
