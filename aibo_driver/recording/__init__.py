"""Recording every stream of a robot to MCAP (``writer``, ``aibo record``) and playing it back
behind the Robot API (``replay``, ``replay://FILE.mcap``). Format: ``aibo_driver/RECORDING.md``."""
