"""Aibo Link, the project's ZeroMQ protocol for sharing one robot (codec in :mod:`protocols.link`).

Client side: :class:`~aibo_driver.link.client.LinkRobot` (``link://``), its subscriber
(``subscriber``) and request pool (``requests``). Server side (``aibo serve``): the I/O loop
(``server``), its clients and lease (``sessions``), the stream publisher (``publisher``), the
counters they keep (``stats``), one handler per op (``ops``), bind checks and CURVE keys
(``keys``). ``cli`` holds ``aibo serve`` and ``aibo keys``.
"""
