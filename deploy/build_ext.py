"""Builds the project's one compiled piece in place: the distance engine's per-evaluation loops
(``rt_core/controller/distance/_fast.c``, plain C on buffers, no library headers). Optional: where
it is missing or fails to build, the engine uses its numpy path (``distance/fast.py``).

    python -m deploy.build_ext [--force]     (deploy/setup-venv runs it)
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

SOURCE = Path(__file__).resolve().parent.parent / "rt_core" / "controller" / "distance" / "_fast.c"


def target() -> Path:
    return SOURCE.with_name("_fast" + sysconfig.get_config_var("EXT_SUFFIX"))


def build(force: bool = False) -> Path:
    """Compile ``_fast.c`` next to itself unless the module is newer than the source."""
    out = target()
    if not force and out.exists() and out.stat().st_mtime >= SOURCE.stat().st_mtime:
        return out
    cc = shlex.split(os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc")[:1]
    include = sysconfig.get_paths()["include"]
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        part = Path(tmp) / out.name
        cmd = cc + ["-O2", "-std=c99", "-fPIC", "-shared", f"-I{include}", str(SOURCE)]
        subprocess.run(cmd + ["-o", str(part), "-lm"], check=True)
        os.replace(part, out)  # atomic: a parallel build or a running import sees one or the other
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deploy.build_ext", description=__doc__)
    parser.add_argument("--force", action="store_true", help="rebuild even if up to date")
    args = parser.parse_args(argv)
    try:
        print(build(args.force))
    except (OSError, subprocess.CalledProcessError) as e:
        print(
            f"build_ext: not built ({e}); the distance engine uses its numpy path", file=sys.stderr
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
