"""``aibo view URL``: a live Foxglove WebSocket view of any robot (and, from ``aibo experiment
--view``, of the brain): ``server`` (foxglove-sdk's server behind ``front``, which accepts both
protocol names and contains slow clients), ``publisher`` (the robot's streams, read like any
consumer's, as the recording encodes them), ``cli``. Reference: ``docs/VIEW.md``."""
