"""The array fields of a :class:`~ipcontrol.models.reduce.ReducedModel` that the
bit-for-bit model tests compare (test_reduce.py, test_systems_parallel.py)."""

REDUCED_MODEL_ARRAYS: tuple[str, ...] = (
    "A",
    "B",
    "x_hat_ref",
    "x_hat_next",
    "C_eq_x",
    "C_eq_u",
    "eq_ref",
    "C_in_x",
    "C_in_u",
    "ineq_ref",
    "Q_hat",
    "R_hat",
    "R_torque_hat",
    "inflation_jacobian",
)
