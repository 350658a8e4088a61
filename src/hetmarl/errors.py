"""The one error type a user sees.

Anything raised as ``HetmarlError`` is bad input (an unknown name, a value out of range, a
missing or corrupt file). The CLI prints its message as one line on stderr and exits with
status 2; library callers catch it like any other exception.
"""


class HetmarlError(ValueError):
    """Bad input: the message names the bad value and what would be valid."""


class NonFiniteError(HetmarlError):
    """The policy, the loss or the gradients became NaN or infinite."""


def first_line(err: BaseException, limit: int = 160) -> str:
    """The first line of a third-party error's message, to quote inside a one-line HetmarlError.

    A message without text gives its type's name. A line longer than ``limit`` keeps its whole
    sentences up to the limit, or else its whole words followed by "...": libraries append
    advice to the reason, and a cut inside a word would read as a different word.
    """
    lines = [line for line in str(err).splitlines() if line.strip()]
    if not lines:
        return type(err).__name__
    text = " ".join(lines[0].split())
    if len(text) <= limit:
        return text
    head = text[: limit + 1]
    sentence = head.rfind(". ")
    if sentence > 0:
        return head[: sentence + 1]
    space = head.rfind(" ")
    return (head[:space] if space > 0 else text[:limit]).rstrip(",;:") + "..."
