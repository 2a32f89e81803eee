"""The emulator's URBI 1.0 side: the sans-I/O kernel that runs client script (``kernel``), the
ERS-7 devices it exposes (``devices``) and the asyncio TCP server around it (``server``)."""
