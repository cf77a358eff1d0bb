import subprocess
import sys


def test_cli_lists_verbs_and_rejects_unknown():
    out = subprocess.run([sys.executable, "-m", "crosshand.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "verbs:" in out.stdout
    bad = subprocess.run([sys.executable, "-m", "crosshand.cli", "frobnicate"], capture_output=True, text=True)
    assert bad.returncode == 2 and "unknown verb" in bad.stderr
