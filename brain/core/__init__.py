"""The environment-agnostic IMRL core: options (Fig. 1), option models, the IMRL agent (Fig. 2)
and parameter hill-climbing. Nothing here knows the Aibo or any robot."""
