"""The bayes-ves command."""

import subprocess
import sys

import pytest

from bayes_ves.cli import main


def test_help_lists_itself(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "bayes-ves" in capsys.readouterr().out


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "bayes_ves.cli", "--version"], capture_output=True,
                         text=True, check=True)
    assert out.stdout.startswith("bayes-ves ")
