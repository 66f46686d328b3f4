"""Errors the toolkit raises for bad user input.

Every error a user can fix (a bad file, a bad value, an impossible setting) is a
`UserInputError`: a `ValueError` whose message says what is wrong, where (file, demo,
config key) and what to do. The CLI prints these without a traceback and exits non-zero.
"""


class UserInputError(ValueError):
    """Bad input a user can fix; the message names what, where and what to do."""
