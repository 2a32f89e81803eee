"""Tekkotsu (CMU) as the emulated ERS-7 serves it: the second firmware, beside ``urbi/``.

``TekkotsuEmulator`` serves, from the same :class:`~emulator.world.simulation.World` the URBI
emulator uses (its own, or a running URBI emulator's): 10031 WorldState every 32 ms, 10011
RawCam (TCP, and UDP after ``connection request``), 10020 ControllerGUI, 10050 walk (3 s
watchdog), 10052 head, 10053 e-stop, 10070 microphone and 10071 speaker. Every byte is
:mod:`protocols.tekkotsu`'s. Facts: ``aibo-remote-interfaces.md`` section 2.

Modules: ``robot`` (sans-I/O: what the commands do to the World, the packets it gives),
``servers`` (asyncio, one class per port, one client per port), ``server`` (the handle: a
thread and clock of its own, or a URBI emulator's loop).

Choices the reference leaves open [INF]:

* The behaviours start stopped (only the ControllerGUI listens) unless ``autostart``; the
  e-stop starts engaged. The menu is one flat "TekkotsuMon" menu; ``!select "name"`` toggles,
  ``"-name"`` starts and ``"#name"`` stops (Pyro's prefixes).
* RawCam starts at y_skip 1, uv_skip 1 (one 208x160 colour JPEG, quality 85) rather than the
  stick's 104x80; frames follow the camera's 30 fps in robot time; UDP's latest
  ``connection request`` takes the stream over (UDP cannot tell a peer has gone).
* The World has no strafe, PWM duty or power model beyond the charge: ``'s'`` is taken but not
  walked, the duties and the power sensors other than PowerRemain are 0.
"""

from emulator.tekkotsu.robot import BEHAVIOURS, CamSettings, TekkotsuRobot
from emulator.tekkotsu.server import MAX_PORT_OFFSET, TekkotsuEmulator

__all__ = ["BEHAVIOURS", "MAX_PORT_OFFSET", "CamSettings", "TekkotsuEmulator", "TekkotsuRobot"]
