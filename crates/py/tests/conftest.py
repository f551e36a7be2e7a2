"""Shared fixtures of the Python tests of `hydraulic_arm_control`.

`cargo xtask test --stage python` runs these after installing the module into target/py-venv;
they can also be run by hand in any environment where the module is installed:
`python -m pytest crates/py/tests`. The comparisons against the command line use the xtask
binary named by HAC_XTASK (the stage passes its own), or else `cargo run --release -p xtask`.
"""

import os
import pathlib
import shlex
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[3]


def xtask_command():
    """The command that runs `cargo xtask` (a list of arguments)."""
    binary = os.environ.get("HAC_XTASK")
    if binary:
        return [binary]
    cargo = os.environ.get("CARGO", "cargo")
    return [cargo, "run", "--release", "--quiet", "--package", "xtask", "--"]


@pytest.fixture(scope="session")
def root():
    return ROOT


@pytest.fixture(scope="session")
def xtask():
    """Runs `cargo xtask ARGS...` in the workspace root; fails the test with its stderr."""

    def run(*args):
        command = xtask_command() + [str(a) for a in args]
        done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
        if done.returncode != 0:
            pytest.fail(f"{shlex.join(command)} exited {done.returncode}:\n{done.stderr}")
        return done

    return run
