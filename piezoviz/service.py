"""What serves in threads of its own from :meth:`Service.start` to :meth:`Service.close`.

A :class:`Service` is also a context manager: ``with`` starts it and closes it, whatever
ends the block.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from types import TracebackType
from typing import Self

__all__ = ["Service"]


class Service(ABC):
    """Started once (:meth:`start`, returning itself), closed once (:meth:`close`)."""

    @abstractmethod
    def start(self) -> Self:
        """Start serving; returns self."""

    @abstractmethod
    def close(self) -> None:
        """Stop serving, and wait for its threads."""

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
