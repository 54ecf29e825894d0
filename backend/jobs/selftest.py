"""Diagnostic job kinds: exercise the engine end to end without touching the robot."""

from __future__ import annotations

import os
import time
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from .context import JobContext
from .registry import job_kind


class SleepParams(BaseModel):
    """Params of ``selftest.sleep``."""

    model_config = ConfigDict(extra="forbid")

    seconds: float = Field(1.0, ge=0.0, le=3600.0, description="Total run time in [s].")
    steps: int = Field(10, ge=1, le=100_000, description="Progress reports over that time.")
    fail: bool = Field(False, description="Raise an error half-way instead of succeeding.")
    telemetry_hz: float = Field(
        0.0, ge=0.0, le=200.0, description="Also publish fake joint-state telemetry at this rate."
    )


class SelftestError(RuntimeError):
    """The failure ``selftest.sleep`` raises on request."""


@job_kind("selftest.sleep", params=SleepParams)
def selftest_sleep(ctx: JobContext, params: SleepParams) -> dict[str, Any]:
    """Sleep ``seconds`` in ``steps`` equal slices, reporting progress and honouring cancel.

    With ``fail`` it raises half-way, so clients can see how a failed job looks. Each slice
    sleeps in one piece: a slice longer than the job's time limit shows that the limit is
    enforced even when the job does not check for it.
    """
    dt = params.seconds / params.steps
    t0 = time.monotonic()
    next_tick = t0
    for i in range(params.steps):
        ctx.check_cancelled()
        if params.fail and i >= params.steps // 2:
            raise SelftestError(f"selftest.sleep failed on purpose at step {i} of {params.steps}")
        end = t0 + (i + 1) * dt
        while params.telemetry_hz > 0 and next_tick < end:
            time.sleep(max(0.0, next_tick - time.monotonic()))
            t = time.monotonic() - t0
            ctx.publish("selftest.joints", {"t": t, "q": [0.1 * t] * 6})
            next_tick += 1.0 / params.telemetry_hz
        time.sleep(max(0.0, end - time.monotonic()))
        ctx.report((i + 1) / params.steps, stage="sleeping", message=f"step {i + 1}/{params.steps}")
    return {
        "steps": params.steps,
        "elapsed_s": time.monotonic() - t0,
        "pid": os.getpid(),
        "attempt": ctx.attempt,
    }


@job_kind("selftest.motion", params=SleepParams, moves_robot=True)
def selftest_motion(ctx: JobContext, params: SleepParams) -> dict[str, Any]:
    """``selftest.sleep`` handled as a job that drives the robot (it moves nothing).

    It shows what happens to robot motion when its worker dies: the job becomes
    ``interrupted`` and waits for an operator to resume or abort it.
    """
    return selftest_sleep(ctx, params)
