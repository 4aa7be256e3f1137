"""What every emulated device shares: served on its own thread between ``start()`` and ``stop()``."""

from __future__ import annotations

from abc import ABC, abstractmethod
from types import TracebackType
from typing import Self


class EmulatedDevice(ABC):
    """An emulator on a pseudo-terminal; ``with device:`` serves it for the block."""

    path: str
    """The /dev/pts path a driver opens."""

    @abstractmethod
    def start(self) -> None:
        """Start serving on a daemon thread."""

    @abstractmethod
    def stop(self) -> None:
        """Stop serving and close the pty. Idempotent and bounded in time."""

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()
