"""The driver's one error hierarchy, as users import it: every error, the Link's and the
recordings' included, comes from ``aibo_driver`` and says whether retrying can help."""

import aibo_driver
from aibo_driver import errors
from aibo_driver.recording import writer as record


def test_every_driver_error_is_exported_and_is_retryable_or_persistent():
    branches = (errors.RetryableError, errors.PersistentError)
    for name in errors.__all__:
        cls = getattr(aibo_driver, name)
        assert cls is getattr(errors, name)
        assert cls in (errors.AiboError, *branches) or issubclass(cls, branches), name


def test_link_and_recording_errors_sit_where_callers_catch_them():
    assert issubclass(aibo_driver.LinkServerLost, aibo_driver.LinkLost)  # retry: it reconnects
    assert issubclass(aibo_driver.LinkVersionError, aibo_driver.ProtocolVersionError)
    for cls in (aibo_driver.LinkRefused, aibo_driver.LeaseHeld, aibo_driver.BadRecording):
        assert issubclass(cls, aibo_driver.PersistentError)
    assert record.BadRecording is aibo_driver.BadRecording  # the old import path still works
