"""The one exception type of vr_uav_msgs_py."""


class MsgsError(ValueError):
    """Bad input at the wire, bag or parameter-file layer: one sentence naming it and why."""
