"""The one exception type of vr_uav_sim."""


class SimError(ValueError):
    """Bad simulation input: one sentence naming the parameter and the limit."""
