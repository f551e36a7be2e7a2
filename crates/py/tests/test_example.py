"""The example script runs and writes its plot (so it cannot rot)."""

import os
import subprocess
import sys


def test_noisy_square_example_writes_a_png(root, tmp_path):
    out = tmp_path / "noisy_square.png"
    script = root / "crates/py/examples/noisy_square.py"
    env = dict(os.environ, MPLBACKEND="Agg")
    done = subprocess.run([sys.executable, str(script), "--out", str(out)],
                          cwd=root, capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 20_000
    assert "max |error| x" in done.stdout
