"""The ``lola`` command as a user meets it, run as a subprocess: ``--version``; errors as one line
on stderr with exit status 2; a missing optional package named with its extra, no traceback; the
progress line of long work on a terminal (a pseudo-terminal here) and nowhere else; values in
error messages as plain numbers.

A missing package is simulated by ``sys.modules[name] = None`` before the command runs (then both
``import name`` and ``importlib.util.find_spec(name)`` see it missing).
"""

from __future__ import annotations

import os
import pty
import subprocess
import sys
import threading
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def lola(*args: str, cwd: Path | None = None, without: tuple[str, ...] = (), timeout=600):
    """``lola ARGS`` with the packages ``without`` made unimportable."""
    code = (
        "import sys\n"
        f"for m in {list(without)!r}: sys.modules[m] = None\n"
        "from deploy.cli import main\n"
        f"sys.exit(main({list(args)!r}))\n"
    )
    return subprocess.run(
        [sys.executable, "-c", code],
        cwd=cwd or ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def lola_on_a_terminal(*args: str, cwd: Path, timeout: float = 600) -> tuple[int, str, str]:
    """``lola ARGS`` with stderr on a pseudo-terminal (stdout a pipe): (status, stdout, what the
    terminal showed)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "deploy.cli", *args],
        cwd=cwd,
        env=ENV,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=slave,
    )
    os.close(slave)
    chunks: list[bytes] = []

    def read() -> None:
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the last writer closed the terminal
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        out, _ = proc.communicate(timeout=timeout)
    finally:
        reader.join(10)
        os.close(master)
    return proc.returncode, out.decode(), b"".join(chunks).decode(errors="replace")


def _one_line_error(res, prefix: str) -> None:
    assert res.returncode == 2, (res.returncode, res.stdout[-500:], res.stderr[-2000:])
    assert res.stdout == ""
    assert "Traceback" not in res.stderr, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(prefix), res.stderr


# ---- version, errors --------------------------------------------------------------------------


def test_version_from_the_package_metadata():
    res = lola("--version")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == f"lola {metadata.version('lola-rca')}"


@pytest.mark.parametrize(
    "args, prefix",
    [
        (("fuzz", "--n", "-5"), "lola fuzz: --n must be >= 1, got -5"),
        (("launch", "flat", "--duration", "-1"), "lola launch: --duration must be"),
        (("launch", "no_such_scenario"), "lola launch: no_such_scenario: no such scenario"),
        (("launch", "flat", "--viewer", "0"), "lola launch: --viewer HZ must be"),
        (("report", "no_such.mcap"), "lola report: no_such.mcap: no such recording"),
        (("soak", "--sample", "0"), "lola soak: --warmup must be >= 0 and --sample > 0"),
        (("config", "--set", "bad"), "lola config: --set takes KEY=VALUE"),
    ],
)
def test_errors_are_one_line_on_stderr(args, prefix, tmp_path):
    _one_line_error(lola(*args, cwd=tmp_path), prefix)


# ---- missing optional packages ----------------------------------------------------------------


def test_report_plots_without_matplotlib_name_the_extra(tmp_path):
    rec = tmp_path / "run.mcap"
    rec.write_bytes(b"")  # the check comes before the recording is read
    res = lola("report", str(rec), "--out", str(tmp_path / "plots"), without=("matplotlib",))
    _one_line_error(res, "lola report: --out (the plots) needs matplotlib, which is not installed")
    assert "pip install 'lola-rca[plots]'" in res.stderr
    assert not (tmp_path / "plots").exists()


def test_video_without_av_names_the_extra_before_the_run(tmp_path):
    res = lola(
        "launch",
        "flat",
        "--mode",
        "lockstep",
        "--video",
        str(tmp_path / "v.mp4"),
        "--record",
        str(tmp_path / "r.mcap"),
        without=("av",),
    )
    _one_line_error(res, "lola launch: --video needs PyAV, which is not installed")
    assert "pip install 'lola-rca[plots]'" in res.stderr
    assert not (tmp_path / "r.mcap").exists()


def test_cluster_without_distributed_names_the_extra(tmp_path):
    res = lola(
        "campaign",
        "--n",
        "1",
        "--cluster",
        "tcp://127.0.0.1:1",
        cwd=tmp_path,
        without=("distributed",),
    )
    _one_line_error(res, "lola campaign: --cluster needs Dask distributed, which is not installed")
    assert "pip install 'lola-rca[cluster]'" in res.stderr


def test_a_missing_extra_deep_in_a_command_is_one_line(monkeypatch, capsys):
    """The safety net in ``deploy.cli.main``: an optional package a command imports late."""
    import argparse

    from deploy import cli

    def run(args):
        raise ModuleNotFoundError("No module named 'av'", name="av")

    real = cli.build_parser

    def parser():
        p = real()
        sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
        sub.add_parser("broken").set_defaults(_run=run)
        return p

    monkeypatch.setattr(cli, "build_parser", parser)
    assert cli.main(["broken"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("lola broken: this needs PyAV") and err.count("\n") == 1


# ---- progress ---------------------------------------------------------------------------------


def test_lockstep_launch_shows_progress_on_a_terminal_only(tmp_path):
    args = ("launch", "flat", "--mode", "lockstep", "--duration", "3", "--record")
    code, out, term = lola_on_a_terminal(*args, str(tmp_path / "a.mcap"), cwd=tmp_path)
    assert code == 0, term[-2000:]
    assert "\rflat lockstep  t " in term and "steps " in term and "x real time" in term, term
    assert "\r" not in out and "flat lockstep  t" not in out  # stdout: the report only
    assert "recorded" in out
    # --json on a terminal: quiet
    code, out, term = lola_on_a_terminal(*args, str(tmp_path / "b.mcap"), "--json", cwd=tmp_path)
    assert code == 0 and "t " not in term.replace("\r\n", ""), term
    assert out.lstrip().startswith("{")
    # not a terminal: quiet
    res = lola(*args, str(tmp_path / "c.mcap"), cwd=tmp_path)
    assert res.returncode == 0 and "lockstep  t" not in res.stderr, res.stderr


def test_realtime_launch_shows_steps_and_misses(tmp_path):
    args = ("launch", "flat", "--duration", "4", "--record", str(tmp_path / "r.mcap"))
    code, out, term = lola_on_a_terminal(*args, cwd=tmp_path)
    assert code == 0, term[-3000:]
    shown = [s for s in term.split("\r") if s.startswith("flat realtime  t ")]
    assert shown, term[-2000:]
    assert "misses " in shown[-1] and "steps " in shown[-1], shown[-1]
    t_last = float(shown[-1].split("  t ", 1)[1].split("/", 1)[0])
    assert t_last > 1.0, shown  # the group's clock went on while it was shown


def test_fuzz_shows_progress_on_a_terminal(tmp_path):
    code, out, term = lola_on_a_terminal(
        "fuzz", "--n", "3000", "--channel", "plan_step", cwd=tmp_path
    )
    assert code == 0, term[-2000:]
    assert "\rfuzz 1/1 plan_step  " in term and "inputs  failures 0" in term, term[-2000:]
    assert "\r" not in out and "total 3000 inputs" in out


def test_campaign_shows_progress_on_the_terminal_not_stdout(tmp_path):
    code, out, term = lola_on_a_terminal(
        "campaign",
        "--n",
        "1",
        "--jobs",
        "1",
        "--kinds",
        "static",
        "--out",
        str(tmp_path / "c"),
        cwd=tmp_path,
    )
    assert code == 0, term[-2000:]
    assert "\rcampaign 0/1  -  " in term and "\rcampaign 1/1  " in term, term[-2000:]
    assert "campaign 0/1" not in out and "\r" not in out


def test_soak_shows_the_launch_progress(tmp_path):
    """``lola soak`` passes ``--progress`` to its launch, whose stderr is this terminal."""
    code, out, term = lola_on_a_terminal(
        "soak",
        "--duration",
        "3",
        "--warmup",
        "0",
        "--sample",
        "1",
        "--record",
        str(tmp_path / "s.mcap"),
        cwd=tmp_path,
    )
    assert code in (0, 1), term[-2000:]  # 1: a 3 s soak does not walk every step
    assert "\rsoak realtime  t " in term and "misses " in term, term[-2000:]
    assert out.startswith("soak soak on "), out[:500]


def test_when_progress_is_wanted():
    import argparse
    import io

    from deploy.progress import wanted

    class Tty(io.StringIO):
        def isatty(self):
            return True

    ns = argparse.Namespace
    assert wanted(ns(json=False), Tty())
    assert not wanted(ns(json=True), Tty())
    assert not wanted(ns(json=False), io.StringIO())
    assert wanted(ns(json=True, progress=True), io.StringIO())
    assert not wanted(ns(json=False, progress=False), Tty())


# ---- plain numbers ----------------------------------------------------------------------------


def test_error_values_are_plain_numbers():
    from rt_core import messages as msgs
    from rt_core.config import ConfigError, load_config
    from rt_core.world.objects import ObjectError, RealObject

    with pytest.raises(ObjectError) as e:
        RealObject(id="b", shape="box", size=(0.1, 0.1, 0.1), position=np.zeros(3), yaw=np.nan)
    assert str(e.value).endswith("got nan") and "np." not in str(e.value)
    with pytest.raises(ObjectError) as e:
        RealObject(id="b", shape="box", size=np.array([0.1, -0.2, 0.1]), position=np.zeros(3))
    assert str(e.value).endswith("got -0.2")
    with pytest.raises(ObjectError) as e:
        RealObject(id="b", shape="box", size=(0.1, 0.1, 0.1), position=[np.float64(np.nan), 0, 0])
    assert str(e.value).endswith("got [nan, 0, 0]")
    with pytest.raises(ConfigError) as e:
        load_config({"robot": {"com_height": np.float64(np.inf)}})
    assert "got inf" in str(e.value) and "np." not in str(e.value)
    assert msgs.errors._short(np.float64(np.nan)) == "nan"
    assert msgs.errors._short(np.arange(3)) == "[0, 1, 2]"
