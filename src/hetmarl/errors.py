"""The one error type a user sees.

Anything raised as ``HetmarlError`` is bad input (an unknown name, a value out of range, a
missing or corrupt file). The CLI prints its message as one line on stderr and exits with
status 2; library callers catch it like any other exception.
"""


class HetmarlError(ValueError):
    """Bad input: the message names the bad value and what would be valid."""


class NonFiniteError(HetmarlError):
    """The policy, the loss or the gradients became NaN or infinite."""
