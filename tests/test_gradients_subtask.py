"""Forward-mode and reverse-mode gradients agree with each other (1e-6) and with central
differences (1e-4) on the adaptive line task with the obstacle subtask's weight among the gains
(the cases and the check: gradient_cases.py, test_gradients.py)."""

import jax

jax.config.update("jax_enable_x64", True)

from test_gradients import check_forward_reverse_central  # noqa: E402


def test_subtask_forward_equals_reverse_equals_central_differences():
    check_forward_reverse_central("adaptive")
