"""A Gymnasium environment over any robot URL (the ``[gym]`` extra); see ``env``."""
