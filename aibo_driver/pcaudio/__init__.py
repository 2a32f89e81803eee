"""The PC's own sound card (sounddevice/PortAudio, the ``[audio]`` extra): the play room's tone,
WAV files, playback and recording (``sound``), and ``aibo tone/listen/say`` (``cli``)."""
