"""README promises: short, its Python example runs, its commands exist, its pictures are there, and
CI runs its test command verbatim."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from modi.cli import build_parser

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()


def indented_commands() -> list[str]:
    return [line.strip() for line in README.splitlines() if line.startswith("    ") and line.strip()]


def test_readme_is_short():
    assert len(README.split()) <= 1200


def test_the_python_example_runs(tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", README, re.S)
    assert len(blocks) == 1 and len(blocks[0].strip().splitlines()) <= 12
    res = subprocess.run([sys.executable, "-c", blocks[0]], cwd=tmp_path, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    assert "(4, 64, " in res.stdout
    assert (tmp_path / "motion0.bvh").stat().st_size > 1000 and (tmp_path / "motion0_again.bvh").is_file()


def test_the_two_commands_and_ci():
    cmds = indented_commands()
    explorer = next(c for c in cmds if "pip" in c and "modi-explorer" in c)
    tests = next(c for c in cmds if "pytest" in c)
    assert explorer.endswith("modi-explorer") and '".[test]"' in tests
    ci = (REPO / ".ci" / "run").read_text()
    assert tests in ci.splitlines()  # verbatim, on a line of its own


def test_every_modi_command_in_the_readme_exists():
    sub = next(a for a in build_parser()._actions if a.dest == "cmd")
    named = set(re.findall(r"`modi ([a-z-]+)", README)) | set(re.findall(r"^\s+modi ([a-z-]+)", README, re.M))
    assert named and not named - set(sub.choices)


def test_pictures_exist_and_are_small():
    pictures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", README)
    assert any(p.endswith(".png") for p in pictures) and any(p.endswith((".gif", ".mp4")) for p in pictures)
    for p in pictures:
        assert (REPO / p).stat().st_size < 2_000_000, p
