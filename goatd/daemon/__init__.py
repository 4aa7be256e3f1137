"""``goatd run``: the daemon. One asyncio process that turns sensors into wheel commands every tick.

* :mod:`goatd.daemon.inputs` — live readings -> the ``goatd.sensors/1`` record -> the estimator's 21 inputs,
  through the very functions the training pipeline uses on a robot log;
* :mod:`goatd.daemon.controller` — one tick's decisions, no I/O: estimator, width, PID, mixing, morphing, safety;
* :mod:`goatd.daemon.scheduler` — the absolute-deadline tick loop, bus I/O on one worker thread, health polling,
  the systemd watchdog pings;
* :mod:`goatd.daemon.clock` — the scheduler's time and waits (the seam a test replaces with virtual time);
* :mod:`goatd.daemon.messages` — the ``state`` and ``diag`` messages, field by field;
* :mod:`goatd.daemon.commands` — the ``cmd/*`` schemas and their strict parsing;
* :mod:`goatd.daemon.telemetry` — the Zenoh declarations: publishing, and commands handed to the event loop;
* :mod:`goatd.daemon.realtime` — SCHED_FIFO for the loop's thread, where the system allows it;
* :mod:`goatd.daemon.app` — bring-up, signals, teardown.

This module holds only the ``daemon:`` config section, so that loading a config never imports torch or zenoh.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from goatd.base.errors import GoatdError
from goatd.base.schema import setting

REPO_ROOT = Path(__file__).resolve().parents[2]
"""Where a relative ``daemon.estimator`` path is looked up: the checkout (or install) goatd runs from."""


class DaemonError(GoatdError):
    """The daemon cannot start or go on (bring-up failed, the estimator does not fit the config)."""


@dataclass(frozen=True, slots=True)
class DaemonSettings:
    estimator: str = setting(
        "policy/goat_estimator.pt",
        doc="the estimator artefact (goatd train writes it); relative paths are taken from goatd's checkout",
    )
    reboot_on_hardware_error: bool = setting(
        False,
        doc=(
            "reboot a motor that reports a hardware error (at most once per reboot_interval_s); false: the wheels "
            "stay stopped and the error is reported until a person looks"
        ),
    )
    reboot_interval_s: float = setting(
        10.0, unit="s", doc="least time between automatic reboots of one motor", ge=1.0, le=3600.0
    )
    realtime_priority: int = setting(
        20,
        doc=(
            "SCHED_FIFO priority of the control loop and the motor bus thread (1..50, within the unit's "
            "LimitRTPRIO); 0: normal scheduling. Refused by the system: normal scheduling, reported in diag"
        ),
        ge=0,
        le=50,
    )
    estimator_every_tick: bool = setting(
        True,
        doc=(
            "step the estimator every tick; false: at the rate it was trained at (its artefact's contract rate_hz, "
            "20 Hz) in a faster loop, its outputs held between steps (measured live at 200 Hz: no better than "
            "every tick; README, Benchmarks)"
        ),
    )
    read_ahead_s: float = setting(
        0.0,
        unit="s",
        doc=(
            "start each tick's motor read this long before its deadline (at most half the period), so that the "
            "sample waits for the tick rather than the tick for the sample, and a slow reply uses the idle end of "
            "the period; 0: read at the deadline (about the read's median, 0.0015 at 200 Hz on 4 Mbit/s)"
        ),
        ge=0.0,
        le=0.05,
    )
    estimator_gap_s: float = setting(
        0.25,
        unit="s",
        doc="estimator steps missed this long (bus or IMU fault) reset its hidden state before the next step",
        ge=0.0,
        le=10.0,
    )

    device_lost_exit_s: float = setting(
        10.0,
        unit="s",
        doc=(
            "a motor bus or IMU gone this long (reopened with back-off meanwhile, wheels stopped) ends the daemon "
            "with exit status 1 and the reason, so systemd restarts it"
        ),
        ge=1.0,
        le=3600.0,
    )

    def estimator_path(self) -> Path:
        path = Path(self.estimator).expanduser()
        return path if path.is_absolute() else REPO_ROOT / path
