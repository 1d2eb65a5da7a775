"""The one exception type of vr_uav_control."""


class ControlError(ValueError):
    """Bad controller, allocator, reference or scenario input.

    The message is one sentence naming the parameter (or field) and the limit it broke.
    Subclasses (bringup.BringupError, figures.MissingDataError) only name a case a caller
    answers differently; `except ControlError` catches them all.
    """
