"""Foxglove's own MCAP reader and schemas for the tests: node with the npm packages of
``tests/node/package.json`` (pinned), installed once into a cache under the temporary directory.

``node_modules()`` returns the cache's ``node_modules`` directory, installing it with npm if it is
not there (CI has the npm registry); it skips the test, saying why, only when node or npm is not
installed, and fails it when the install fails. ``read_mcap(path)`` runs
``tests/node/read_mcap.cjs`` on a file.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import pytest

HERE = Path(__file__).resolve().parent / "node"
PACKAGE = HERE / "package.json"


def _cache_dir() -> Path:
    digest = hashlib.sha256(PACKAGE.read_bytes()).hexdigest()[:12]
    return Path(tempfile.gettempdir()) / "lola-test-npm" / digest


def node_modules() -> Path:
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.skip("node and npm are needed to read recordings with @mcap/core (not installed)")
    cache = _cache_dir()
    done = cache / "node_modules" / ".lola-installed"
    if not done.exists():
        cache.mkdir(parents=True, exist_ok=True)
        shutil.copy(PACKAGE, cache / "package.json")
        r = subprocess.run(
            [npm, "install", "--no-audit", "--no-fund", "--no-package-lock", "--ignore-scripts"],
            cwd=cache,
            capture_output=True,
            text=True,
            timeout=300,
        )
        if r.returncode != 0:  # CI reaches the npm registry: a failed install is a failure
            pytest.fail(f"npm could not install {PACKAGE.name}'s packages: {r.stderr[-500:]}")
        done.write_text("ok\n")
    return cache / "node_modules"


def run_node(script: Path, *args: str, timeout: float = 300) -> Any:
    """Run a node script of tests/node with the cached packages; its stdout parsed as JSON."""
    mods = node_modules()
    r = subprocess.run(
        ["node", str(script), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "NODE_PATH": str(mods)},
    )
    assert r.returncode == 0, f"{script.name} failed: {r.stderr[-2000:]}"
    return json.loads(r.stdout)


def read_mcap(path: Path, *flags: str) -> dict[str, Any]:
    """{"indexed": ..., "stream": ...}: what @mcap/core's two readers read of ``path``."""
    return run_node(HERE / "read_mcap.cjs", str(path), *flags)
