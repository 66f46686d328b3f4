"""Errors the toolkit raises for bad user input.

Every error a user can fix (a bad file, a bad value, an impossible setting) is a
`UserInputError`: a `ValueError` whose message says what is wrong, where (file, demo,
config key) and what to do. The CLI prints these without a traceback and exits non-zero.
`check_number` and `check_integer` check one config value and name its key.
"""

import math
import numbers


class UserInputError(ValueError):
    """Bad input a user can fix; the message names what, where and what to do."""


def check_number(
    value, key: str, low: float, low_open: bool, high: float | None = None, high_open=False
) -> float:
    """`value` as a float, or a UserInputError naming `key` ("stomp.tol") and the range."""
    ok = (
        not isinstance(value, bool)
        and isinstance(value, numbers.Real)
        and math.isfinite(value)
        and (value > low if low_open else value >= low)
        and (high is None or (value < high if high_open else value <= high))
    )
    if not ok:
        rng = f"{'>' if low_open else '>='} {low}"
        if high is not None:
            rng += f" and {'<' if high_open else '<='} {high}"
        raise UserInputError(f"{key}={value!r} must be a finite number {rng}")
    return float(value)


def check_integer(value, key: str, low: int) -> int:
    """`value` as an int >= low, or a UserInputError naming `key`."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
        raise UserInputError(f"{key}={value!r} must be an integer >= {low}")
    return int(value)
