"""Typed errors of the wire side; each names where the bad input came from."""

from __future__ import annotations


class WireError(Exception):
    """Base class of the wire's errors."""


class LinkUrlError(WireError, ValueError):
    """An endpoint URL that cannot be used (``--api-url``, ``--gcs-url``)."""

    def __init__(self, url: str, problem: str) -> None:
        super().__init__(f"link URL {url!r}: {problem}")
        self.url = url
        self.problem = problem


class SigningKeyError(WireError, ValueError):
    """A signing key file that is missing or not 32 raw bytes / 64 hex characters."""

    def __init__(self, path: str, problem: str) -> None:
        super().__init__(f"{path}: signing key: {problem}")
        self.path = path
        self.problem = problem


class CliValueError(WireError, ValueError):
    """A command-line value that does not parse (``--spawn``, ``--home``...)."""

    def __init__(self, option: str, value: str, problem: str) -> None:
        super().__init__(f"{option} {value!r}: {problem}")
        self.option = option
        self.value = value
        self.problem = problem
