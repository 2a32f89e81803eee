"""The playroom of Singh, Barto & Chentanez (NIPS 2004) as a Gymnasium environment (``env``)."""

from brain.playroom2004.env import PlayroomEnv, PlayroomObs, decode, encode

__all__ = ["PlayroomEnv", "PlayroomObs", "decode", "encode"]
