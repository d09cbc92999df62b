"""Parameter-vector layouts of the QArm models (kept free of sympy: the runtime imports them)."""

# Symbol order of the 4-joint physical parameter vector (shared with adaptarm.models.qarm).
PARAM_NAMES_4 = (
    "m1", "m2", "m3", "m4", "lc1", "lc2", "lc3", "lc4",
    "I1A", "I2A", "I2L", "I3A", "I3L", "I4A", "I4L", "m_L",
    "lambda1", "lambda2", "lambda3", "g",
)
# The thesis's adapted parameters (3.6), for the shoulder/elbow model.
PHI_NAMES_2 = ("m2", "I2L", "m3", "I3L", "m4", "I4L")
# Rigid-body parameters the 4-joint dynamics are linear in (lengths and COM distances known).
PHI_NAMES_4 = ("I1A", "m2", "I2A", "I2L", "m3", "I3A", "I3L", "m4", "I4A", "I4L", "m_L")

__all__ = ["PARAM_NAMES_4", "PHI_NAMES_2", "PHI_NAMES_4"]
