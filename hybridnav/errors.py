"""One exception type for every user-facing failure.

The CLI prints a HybridnavError as a single line and exits non-zero, so each message must say
which file and key went wrong and how to fix it. Anything else that escapes is a bug and keeps
its traceback.
"""


class HybridnavError(Exception):
    """A failure caused by input, configuration or environment, not by a bug."""


def where(path: object, key: str | None = None) -> str:
    """Format 'file[key]' so every error names its location the same way."""
    return f"{path}[{key}]" if key else str(path)
