"""The controller's input watchdogs (rt_core/controller/watchdog.py) and the report's reading of
plans and segments (deploy/report/build.py, deploy/record/mcap_read.py), on hand-made inputs. The
same rules with the real processes: tests/test_faults_messages.py and
tests/test_faults_processes.py."""

from __future__ import annotations

from types import SimpleNamespace

from deploy.record.mcap_read import recording_segments, segment_path
from deploy.record.recorder import RunRecorder
from deploy.report.build import _plan_chain
from rt_core.controller.watchdog import OBSTACLE_MAX_AGE, ObstacleWatch, plan_refusal


def _snap(t: float, source: str = "perception") -> dict:
    return {"source": source, "t": t}


def test_obstacle_snapshots_out_of_order_stale_or_from_the_future_are_refused():
    w = ObstacleWatch()
    assert w.check(_snap(1.0), now=1.01) is None
    assert w.check(_snap(1.0), now=1.02) is None  # a duplicate: idempotent, accepted
    older = w.check(_snap(0.95), now=1.03)
    assert older is not None and older.reason == "bad_value" and "out of order" in older.detail
    assert w.check(_snap(0.9, "cli"), now=1.03) is None  # another source has its own order
    stale = w.check(_snap(0.2, "other"), now=1.05)
    assert stale is not None and "stale" in stale.detail
    future = w.check(_snap(9.0), now=1.1)
    assert future is not None and "ahead" in future.detail
    assert w.newest["perception"] == 1.0  # refused stamps change nothing
    assert w.check(_snap(1.1), now=1.1) is None


def test_obstacle_age_counts_from_the_start_and_from_the_newest_accepted_snapshot():
    w = ObstacleWatch()
    assert not w.stale(OBSTACLE_MAX_AGE - 0.01)  # nothing yet, but the group has just started
    assert w.stale(OBSTACLE_MAX_AGE + 0.01)
    w.check(_snap(2.0), now=2.0)
    assert not w.stale(2.0 + OBSTACLE_MAX_AGE - 0.01)
    assert w.stale(2.0 + OBSTACLE_MAX_AGE + 0.01)
    w.check(_snap(2.0 - 0.3), now=2.7)  # out of order: does not refresh
    assert w.stale(2.7)


def _plan(index: int, t_start: float, t_end: float):
    return SimpleNamespace(index=index, t_start=t_start, t_end=t_end)


def test_plans_are_taken_in_order_and_continuing_the_previous_one():
    p0, p1 = _plan(0, 0.0, 1.8), _plan(1, 1.8, 2.8)
    assert plan_refusal(p0, None) is None
    assert plan_refusal(p1, p0) is None
    assert "duplicate" in plan_refusal(p1, p1).detail
    assert "duplicate" in plan_refusal(p0, p1).detail
    assert "out of order" in plan_refusal(_plan(4, 1.8, 2.8), p1).detail
    stale = plan_refusal(_plan(2, 1.8, 2.8), p1)  # the index waited for, but not this walk's step
    assert stale is not None and "stale" in stale.detail
    assert plan_refusal(_plan(1, 0.0, 1.8), None) is not None  # the first plan is step 0


def _msg(index: int, t_start: float, t_end: float) -> dict:
    return {"index": index, "t_start": t_start, "t_end": t_end}


def test_the_report_walks_the_plan_chain_the_controller_could_use():
    real = [_msg(0, 0.0, 1.8), _msg(1, 1.8, 2.8), _msg(2, 2.8, 3.8)]
    forged = [_msg(1, 1.8, 2.8), _msg(0, 0.0, 1.8), _msg(4, 1.8, 2.8), _msg(2, 1.8, 2.8)]
    recorded = [(0, real[0]), (0, real[1]), *((0, f) for f in forged), (0, real[2])]
    assert _plan_chain(recorded) == real
    # across a gap between segments, indices may be missing; within a segment they may not
    assert _plan_chain([(0, real[0]), (1, real[2])]) == [real[0], real[2]]
    assert _plan_chain([(0, real[0]), (0, real[2])]) == [real[0]]
    assert _plan_chain([(0, real[1]), (0, real[2])]) == []
    assert _plan_chain([(0, real[1]), (0, real[2])], late_start=True) == real[1:]


def test_segments_are_found_by_name_and_run_id(tmp_path):
    first = tmp_path / "run.mcap"
    assert segment_path(first, 0) == first and segment_path(first, 2) == tmp_path / "run.2.mcap"
    for n, run_id in ((0, "a"), (1, "a"), (2, "b")):
        RunRecorder(
            segment_path(first, n),
            metadata={"run_id": run_id, "segment": str(n)},
            background_flush=False,
        ).close()
    assert recording_segments(first) == [first, tmp_path / "run.1.mcap"]  # run.2 is another run's
    cut = tmp_path / "cut.mcap"
    rec = RunRecorder(cut, metadata={"run_id": "c", "segment": "0"}, background_flush=False)
    rec.flush()  # never closed, as after a kill -9: no summary, the metadata is still read
    RunRecorder(
        segment_path(cut, 1), metadata={"run_id": "c", "segment": "1"}, background_flush=False
    ).close()
    assert recording_segments(cut) == [cut, tmp_path / "cut.1.mcap"]
    RunRecorder(tmp_path / "old.mcap", background_flush=False).close()  # no run id: never merged
    RunRecorder(tmp_path / "old.1.mcap", background_flush=False).close()
    assert recording_segments(tmp_path / "old.mcap") == [tmp_path / "old.mcap"]
