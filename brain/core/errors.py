"""The brain's own errors, in the project's one hierarchy (:mod:`protocols.errors`).

Bad arguments, unknown names, wrong types and calls out of order raise the generic
:class:`~protocols.errors.BadArgument`, :class:`~protocols.errors.UnknownName`,
:class:`~protocols.errors.WrongType` and :class:`~protocols.errors.WrongState`. Only what a caller
handles apart has a class of its own here.
"""

from __future__ import annotations

from protocols.errors import BadArgument

__all__ = ["BadDocument"]


class BadDocument(BadArgument):
    """A saved document (the ``imrl-skills`` JSON of :class:`~brain.core.options.SkillKB`, an
    option model, an encoded state) that is not JSON, not of its format or version, or malformed:
    a file to regenerate or replace, where other bad arguments are a call to fix."""
