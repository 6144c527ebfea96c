"""``lola fuzz [--n N] [--seed S] [--channel NAME] [--json]``: the run and the command.

``run_channel`` generates ``n`` inputs for one channel from a seeded ``random.Random`` and
decodes them under a watchdog (an input slower than ``HANG_S`` is a hang) with numpy's
floating-point warnings as errors; it counts accepted and rejected inputs (by reason), crashes,
hangs, wrongly accepted values (``oracles``) and masked crashes, and checks that
``messages.Rejections`` counted and logged every rejection. A failing input is reported with
the seed, its index, the mutation and the input itself; ``lola fuzz --seed S --channel C --n
INDEX+1`` generates it again. docs/reliability.md says what is fuzzed and how.
"""

from __future__ import annotations

import argparse
import json
import logging
import random
import signal
import sys
import threading
import time
import traceback
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from deploy.fuzz.oracles import HOOK_ERRORS
from deploy.fuzz.targets import CHANNELS, MessageTarget, Target
from deploy.progress import ProgressLine, add_progress_flag, clock, wanted
from rt_core import messages as msgs

#: the seed of ``lola fuzz`` and of the test suite, unless given
DEFAULT_SEED = 20240611
#: inputs per channel of ``lola fuzz`` and of the test suite
DEFAULT_N = 100_000
#: an input that takes longer than this is reported as a hang (s)
HANG_S = 5.0
#: failures kept per channel with their full input
KEEP_FAILURES = 5
#: inputs between two calls of ``run_channel``'s ``on_progress``
PROGRESS_EVERY = 500


def _short(data: Any, n: int = 2000) -> str:
    """The input as text for a failure report: bytes as hex, anything else as repr, cut to ``n``."""
    if isinstance(data, (bytes, bytearray)):
        text = f"bytes[{len(data)}] hex " + bytes(data).hex()
    else:
        text = f"{type(data).__name__} " + repr(data)
    return text if len(text) <= n else text[: n - 20] + f"... ({len(text)} chars)"


# ---- results -----------------------------------------------------------------------------------


@dataclass
class Failure:
    """One input that crashed a decoder, hung it, or was accepted although invalid."""

    kind: str  # crash | hang | invalid_accepted | empty_reason | masked_crash
    index: int
    how: str
    key: str
    error: str
    where: str
    input: str

    def text(self, channel: str, seed: int) -> str:
        return (
            f"{channel} seed={seed} index={self.index} [{self.kind}] "
            f"mutation={self.how} key={self.key}\n"
            f"  error: {self.error}\n  at: {self.where}\n  input: {self.input}\n"
            f"  reproduce: lola fuzz --seed {seed} --channel {channel} --n {self.index + 1}"
        )


@dataclass
class ChannelResult:
    """Counts of one channel's run; ``ok`` when nothing crashed, hung or was wrongly accepted."""

    channel: str
    seed: int
    inputs: int = 0
    accepted: int = 0
    rejected: int = 0
    rejected_by_reason: dict[str, int] = field(default_factory=dict)
    mutations: dict[str, int] = field(default_factory=dict)
    crashes: int = 0
    hangs: int = 0
    invalid_accepted: int = 0
    empty_reasons: int = 0
    masked_crashes: int = 0
    hook_errors: dict[str, int] = field(default_factory=dict)
    counting_errors: list[str] = field(default_factory=list)
    failures: list[Failure] = field(default_factory=list)
    seconds: float = 0.0
    slowest_input_s: float = 0.0

    def failed_checks(self) -> list[str]:
        """The names of the checks this run failed (empty: all passed)."""
        return [
            name
            for name, bad in (
                ("crashes", self.crashes),
                ("hangs", self.hangs),
                ("invalid_accepted", self.invalid_accepted),
                ("empty_reasons", self.empty_reasons),
                ("counting", self.counting_errors),
                ("masked_crashes", self.masked_crashes),
            )
            if bad
        ]

    @property
    def ok(self) -> bool:
        return not self.failed_checks()

    def report(self) -> str:
        """Every failure with seed, index and input, for an assertion message."""
        lines = [
            f"{self.channel}: {self.crashes} crashes, {self.hangs} hangs, "
            f"{self.invalid_accepted} invalid accepted, {self.empty_reasons} empty reasons, "
            f"{self.masked_crashes} masked crashes of a registered decoder (seed {self.seed})"
        ]
        lines += [f.text(self.channel, self.seed) for f in self.failures]
        lines += [f"counting: {c}" for c in self.counting_errors]
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        return {
            "channel": self.channel,
            "seed": self.seed,
            "inputs": self.inputs,
            "accepted": self.accepted,
            "rejected": self.rejected,
            "rejected_by_reason": dict(sorted(self.rejected_by_reason.items())),
            "crashes": self.crashes,
            "hangs": self.hangs,
            "invalid_accepted": self.invalid_accepted,
            "empty_reasons": self.empty_reasons,
            "counting_errors": self.counting_errors,
            "masked_crashes": self.masked_crashes,
            "hook_errors": dict(sorted(self.hook_errors.items())),
            "seconds": round(self.seconds, 3),
            "slowest_input_s": round(self.slowest_input_s, 6),
            "mutations": dict(sorted(self.mutations.items())),
            "failures": [f.__dict__ for f in self.failures],
        }


# ---- the run -----------------------------------------------------------------------------------


class _Hang(BaseException):
    """Raised by the watchdog in the decoding thread when one input takes longer than HANG_S."""


class _CountingHandler(logging.Handler):
    """Keeps a run's rejection log lines (the logger does not propagate them to the terminal)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


class _Watchdog:
    """Turns an input slower than ``limit`` s into a ``_Hang`` raised in the decoding thread.

    A timer signal every 0.5 s compares the input counter with its last value: cheap for the
    loop (one attribute write per input), and only possible in the main thread (elsewhere the
    run goes without it).
    """

    def __init__(self, limit: float) -> None:
        self.limit = limit
        self.index = -1
        self._seen, self._since = -2, time.monotonic()
        self._active = False
        self._old: Any = None

    def __enter__(self) -> _Watchdog:
        if hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGALRM, self._tick)
            signal.setitimer(signal.ITIMER_REAL, 0.5, 0.5)
            self._active = True
        return self

    def _tick(self, signum: int, frame: Any) -> None:
        now = time.monotonic()
        if self.index != self._seen:
            self._seen, self._since = self.index, now
        elif self.index >= 0 and now - self._since > self.limit:
            self._since = now
            raise _Hang(f"one input took more than {self.limit} s")

    def __exit__(self, *exc: object) -> None:
        if self._active:
            signal.setitimer(signal.ITIMER_REAL, 0, 0)
            signal.signal(signal.SIGALRM, self._old)


def _where(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    return f"{tb[-1].filename}:{tb[-1].lineno} in {tb[-1].name}" if tb else "?"


def run_channel(
    channel: str,
    n: int = DEFAULT_N,
    seed: int = DEFAULT_SEED,
    target: Target | None = None,
    hang_s: float = HANG_S,
    on_progress: Callable[[int, ChannelResult], None] | None = None,
) -> ChannelResult:
    """Generate ``n`` inputs for ``channel`` from ``seed`` and decode them: counts and failures.

    ``target`` replaces the channel's own (the tests pass a deliberately broken decoder to see
    that the run notices). Numpy floating-point warnings count as crashes: a decoder that
    computes with overflowing numbers has accepted something absurd. ``on_progress(i, result)``
    is called every ``PROGRESS_EVERY`` inputs.
    """
    tgt = target if target is not None else CHANNELS[channel]()
    res = ChannelResult(channel, seed)
    rng = random.Random(f"lola-fuzz:{seed}:{channel}")
    handler = _CountingHandler()
    rej_log = logging.Logger(f"lola.fuzz.{channel}")
    rej_log.addHandler(handler)
    if isinstance(tgt, MessageTarget):
        if tgt.rejections is None:
            tgt.rejections = msgs.Rejections(process="fuzz", log_interval=1.0, logger=rej_log)
        else:  # a test's own counter: its lines are checked the same way
            tgt.rejections.logger = rej_log
    errors = tgt.errors
    reasons = res.rejected_by_reason
    mutations = res.mutations
    slowest = 0.0
    clock = time.perf_counter
    t_start = clock()
    with _Watchdog(hang_s) as dog, warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        for i in range(n):
            if on_progress is not None and i % PROGRESS_EVERY == 0:
                on_progress(i, res)
            data, key, how = tgt.case(rng, i)
            cat = how.split("@", 1)[0].split("=", 1)[0]
            mutations[cat] = mutations.get(cat, 0) + 1
            dog.index = i
            t0 = clock()
            failure: tuple[str, BaseException | None, str] | None = None
            try:
                out = tgt.decode(data, key)
            except errors as err:
                res.rejected += 1
                r = tgt.reason(err)
                reasons[r] = reasons.get(r, 0) + 1
                detail = (
                    getattr(err, "detail", None) if isinstance(err, msgs.MessageError) else str(err)
                )
                if not detail or not str(err).strip():
                    res.empty_reasons += 1
                    failure = ("empty_reason", err, f"{type(err).__name__} without a reason")
                elif r == "invalid" and isinstance(err, msgs.MessageError):
                    wrapped = err.detail.split(":", 1)[0]
                    res.hook_errors[wrapped] = res.hook_errors.get(wrapped, 0) + 1
                    if wrapped not in HOOK_ERRORS:
                        res.masked_crashes += 1
                        # the hook's own exception survives as the context of the wrapping
                        # MessageError
                        failure = ("masked_crash", err.__context__ or err, err.detail[:500])
            except _Hang as exc:
                res.hangs += 1
                failure = ("hang", exc, str(exc))
            except (KeyboardInterrupt, SystemExit):
                raise
            except BaseException as exc:  # noqa: BLE001 (the point: anything else is a crash)
                res.crashes += 1
                failure = ("crash", exc, f"{type(exc).__name__}: {exc}"[:500])
            else:
                res.accepted += 1
                try:
                    problem = tgt.check(out, data, key)
                except Exception as exc:  # noqa: BLE001 (e.g. sampling an accepted plan overflows)
                    problem = f"using the accepted value raised {type(exc).__name__}: {exc}"
                if problem:
                    res.invalid_accepted += 1
                    failure = ("invalid_accepted", None, problem)
            dt = clock() - t0
            if dt > slowest:
                slowest = dt
            if failure is not None and len(res.failures) < KEEP_FAILURES:
                kind, exc, text = failure
                res.failures.append(
                    Failure(kind, i, how, key, text, _where(exc) if exc else "-", _short(data))
                )
        dog.index = -1
    res.inputs = n
    res.seconds = clock() - t_start
    res.slowest_input_s = slowest
    if isinstance(tgt, MessageTarget):
        _check_counting(tgt.rejections, res, handler.lines)  # type: ignore[arg-type]
    return res


def _check_counting(rej: msgs.Rejections, res: ChannelResult, lines: list[str]) -> None:
    """``Rejections`` counted every rejection, per reason, and logged each reason at least once."""
    if rej.total != res.rejected:
        res.counting_errors.append(
            f"Rejections.total {rej.total} != {res.rejected} rejected inputs"
        )
    per_reason: dict[str, int] = {}
    for per in rej.as_dict().values():
        for r, c in per.items():
            per_reason[r] = per_reason.get(r, 0) + c
    if per_reason != res.rejected_by_reason:
        res.counting_errors.append(
            f"Rejections per reason {per_reason} != {res.rejected_by_reason}"
        )
    for r in per_reason:
        if not any(f": {r}: " in line for line in lines):
            res.counting_errors.append(f"no log line for reason {r}")


def run_all(
    channels: Sequence[str] | None = None, n: int = DEFAULT_N, seed: int = DEFAULT_SEED
) -> list[ChannelResult]:
    """``run_channel`` for each of ``channels`` (default: all)."""
    return [run_channel(c, n, seed) for c in (channels or list(CHANNELS))]


# ---- command line ------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--n", type=int, default=DEFAULT_N, help=f"inputs per channel (default {DEFAULT_N:,})"
    )
    parser.add_argument(
        "--seed", type=int, default=DEFAULT_SEED, help=f"random seed (default {DEFAULT_SEED})"
    )
    parser.add_argument(
        "--channel",
        action="append",
        choices=list(CHANNELS),
        metavar="NAME",
        help="only this channel (repeatable); one of: " + ", ".join(CHANNELS),
    )
    parser.add_argument("--json", action="store_true", help="print JSON for tools")
    add_progress_flag(parser)


def run(args: argparse.Namespace) -> int:
    """Fuzz the chosen channels; exit 1 when any input crashed or hung, was accepted although
    invalid, or made a registered decoder fail with an undocumented exception (column "masked")."""
    if args.n < 1:
        print(f"lola fuzz: --n must be >= 1, got {args.n}", file=sys.stderr)
        return 2
    results = []
    if not args.json:
        print(
            f"{'channel':20s} {'inputs':>8s} {'accepted':>8s} {'rejected':>8s} "
            f"{'crashes':>7s} {'invalid':>7s} {'masked':>6s} {'time s':>7s}  rejected by reason"
        )
    channels = args.channel or list(CHANNELS)
    line = ProgressLine(wanted(args))

    def show(k: int, ch: str, i: int, res: ChannelResult) -> None:
        bad = sum(r.crashes + r.hangs + r.invalid_accepted for r in results)
        bad += res.crashes + res.hangs + res.invalid_accepted
        line.show(
            f"fuzz {k + 1}/{len(channels)} {ch}  {i}/{args.n} inputs  failures {bad}  "
            f"{clock(line.elapsed)}"
        )

    for k, ch in enumerate(channels):
        progress = (lambda i, r, k=k, ch=ch: show(k, ch, i, r)) if line.enabled else None
        try:
            res = run_channel(ch, args.n, args.seed, on_progress=progress)
        finally:
            line.close()
        results.append(res)
        if not args.json:
            why = ", ".join(
                f"{k} {v}" for k, v in sorted(res.rejected_by_reason.items(), key=lambda kv: -kv[1])
            )
            print(
                f"{ch:20s} {res.inputs:8d} {res.accepted:8d} {res.rejected:8d} "
                f"{res.crashes + res.hangs:7d} {res.invalid_accepted:7d} {res.masked_crashes:6d} "
                f"{res.seconds:7.1f}  {why}",
                flush=True,
            )
            if not res.ok:
                print(res.report(), flush=True)
    ok = all(r.ok for r in results)
    if args.json:
        print(
            json.dumps(
                {
                    "schema": "lola.fuzz/1",
                    "seed": args.seed,
                    "n": args.n,
                    "ok": ok,
                    "seconds": round(sum(r.seconds for r in results), 3),
                    "channels": [r.as_dict() for r in results],
                },
                indent=2,
            )
        )
    else:
        print(
            f"total {sum(r.inputs for r in results)} inputs in "
            f"{sum(r.seconds for r in results):.1f} s, seed {args.seed}: "
            f"{'no crash' if ok else 'FAILURES above'}"
        )
    return 0 if ok else 1
