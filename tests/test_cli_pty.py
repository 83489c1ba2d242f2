"""The CLI under a pseudo-terminal: progress bars (tqdm) are drawn, as for a user at a terminal.

Batches turn their progress bar on by themselves when stderr is a terminal, which a
test's captured output never is; here the CLI runs in a subprocess whose stdin, stdout
and stderr are a pty.
"""

import os
import subprocess
import sys
import time

import pytest

from bayes_ves.curves.simulate import simulate_curve
from bayes_ves.curves.text import save_text

from support import FAST_CLI

pty = pytest.importorskip("pty", reason="needs pseudo-terminals (POSIX)")


def _under_pty(args, *, pre="", timeout=240):
    """Run ``python -c 'pre; cli.main(args)'`` on a pty; returns (exit status, everything it wrote)."""
    import fcntl
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))   # a new pty is 0 x 0: no bar
    code = f"import sys\n{pre}\nfrom bayes_ves.cli import main\nsys.exit(main(sys.argv[1:]))"
    env = {**os.environ, "TERM": "xterm"}
    p = subprocess.Popen([sys.executable, "-c", code, *map(str, args)], stdin=slave, stdout=slave, stderr=slave,
                         env=env, close_fds=True)
    os.close(slave)
    chunks, end = [], time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            data = os.read(master, 65536)
        except OSError:                     # EIO: the other side is closed
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    rc = p.wait(timeout=max(1.0, end - time.monotonic()))
    return rc, b"".join(chunks).decode("utf-8", "replace")


@pytest.fixture
def curves(tmp_path):
    return [save_text(simulate_curve(T0=5e-4, K_A=0.1, radius=10e-6, n_points=150, max_depth_m=2e-6, rng=k),
                      tmp_path / f"c{k}.csv") for k in range(2)]


def test_fit_progress_bar(tmp_path, curves):
    rc, text = _under_pty(["fit", curves[0], "--progress", "--method", "emcee", "--out", tmp_path / "o", *FAST_CLI])
    assert rc == 0, text
    assert "emcee" in text and "step" in text and "%|" in text          # tqdm's bar
    assert "Traceback" not in text and "ModuleNotFoundError" not in text


def test_batch_progress_bar_on_a_terminal(tmp_path, curves):
    rc, text = _under_pty(["fit", *curves, "--jobs", "1", "--out", tmp_path / "o", *FAST_CLI])
    assert rc == 0, text
    assert "fits" in text and "curve" in text and "2/2" in text
    assert "2 of 2 curves done, 0 failed" in text and "Traceback" not in text


@pytest.mark.parametrize("mode", [["--progress"], ["--jobs", "1"]], ids=["fit", "batch"])
def test_without_tqdm_no_bar_and_a_note(tmp_path, curves, mode):
    rc, text = _under_pty(["fit", curves[0], *mode, "--out", tmp_path / "o", *FAST_CLI],
                          pre="sys.modules['tqdm'] = None  # import tqdm now fails")
    assert rc == 0, text
    assert "note: no progress bar: tqdm is not installed (pip install tqdm)" in text
    assert "Traceback" not in text
