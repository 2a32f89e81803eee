"""The environment-agnostic IMRL core: options (Fig. 1), option models, the IMRL agent (Fig. 2)
and parameter hill-climbing, with their errors (``errors``). Nothing here knows the Aibo or any
robot: of the rest of the project only the error hierarchy, ``protocols.errors``, is imported."""
