"""The README's five-minute tour stays in step with the CLI: every `cube3 ...` line of it parses
with today's options, and its first render (the README picture's command) runs, small."""
import re
import shlex
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def tour_commands() -> list[str]:
    text = (REPO / "README.md").read_text()
    block = text.split("## A five-minute tour", 1)[1].split("```", 2)[1]
    lines, cur = [], ""
    for raw in block.splitlines():
        line = raw.split("#", 1)[0].rstrip() if not raw.lstrip().startswith("FROG=") else raw.rstrip()
        cur += line.rstrip("\\").strip() + " " if line.endswith("\\") else line.strip()
        if not line.endswith("\\"):
            if cur.strip():
                lines.append(cur.strip())
            cur = ""
    return [c.rstrip("&").strip() for c in lines if c.startswith("cube3 ")]


def test_every_tour_command_parses():
    from cube3_app.cli import build_parser

    cmds = tour_commands()
    assert {c.split()[1] for c in cmds} >= {"render", "serve", "view", "scan"}, cmds
    parser = build_parser()
    for cmd in cmds:
        argv = [a.replace("$FROG", "frog.vti") for a in shlex.split(cmd)[1:]]
        parser.parse_args(argv)  # SystemExit (exit code 2) on an option the CLI does not have


def test_the_picture_command_runs(tmp_path):
    from pyvista import examples

    cmd = next(c for c in tour_commands() if c.startswith("cube3 render") and "frog.png" in c)
    argv = [a.replace("$FROG", examples.frogtissuesfile) for a in shlex.split(cmd)[1:]]
    argv = [str(tmp_path / "frog.png") if a == "frog.png" else a for a in argv]
    argv[argv.index("--size") + 1] = "70x45"  # the picture's command, at a test's size
    r = subprocess.run([sys.executable, "-m", "cube3_app.cli", *argv], capture_output=True, text=True, timeout=300,
                       cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert re.search(r"wrote .*frog\.png \(1 frame, 70x45, composite, preset labels", r.stdout), r.stdout
