"""The README's five-minute tour runs as it is written: its code block, taken from README.md,
goes to bash as one script, from `source .venv/bin/activate` to the closing `kill %1`, with
$CUBE3_SERVER and $CUBE3_WEB_PORT set to free ports as the README says a reader may."""
import os
import shlex
import signal
import socket
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TOUR_SECONDS = 240  # the whole tour, the frog picture at its README size included


def tour_block() -> str:
    text = (REPO / "README.md").read_text()
    return text.split("## A five-minute tour", 1)[1].split("```", 2)[1]


def tour_commands() -> list[str]:
    """The `cube3 ...` command lines of the tour, continuation lines joined, comments and a
    trailing `&` dropped."""
    lines, cur = [], ""
    for raw in tour_block().splitlines():
        line = raw.split("#", 1)[0].rstrip() if not raw.lstrip().startswith("FROG=") else raw.rstrip()
        cur += line.rstrip("\\").strip() + " " if line.endswith("\\") else line.strip()
        if not line.endswith("\\"):
            if cur.strip():
                lines.append(cur.strip())
            cur = ""
    return [c.rstrip("&").strip() for c in lines if c.startswith("cube3 ")]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_every_tour_command_parses():
    from cube3_app.cli import build_parser

    cmds = tour_commands()
    assert {c.split()[1] for c in cmds} >= {"render", "serve", "view", "scan", "upload", "datasets"}, cmds
    parser = build_parser()
    for cmd in cmds:
        argv = [a.replace("$FROG", "frog.vti") for a in shlex.split(cmd)[1:]]
        parser.parse_args(argv)  # SystemExit (exit code 2) on an option the CLI does not have


def test_the_tour_runs_as_written(tmp_path):
    """In a folder of its own that has the repository's .venv and docs/ (all the tour reads),
    so that its frog.png and frames/ do not land in the repository."""
    for name in (".venv", "docs"):
        (tmp_path / name).symlink_to(REPO / name)
    env = {**os.environ, "CUBE3_SERVER": f"127.0.0.1:{free_port()}", "CUBE3_WEB_PORT": str(free_port()),
           "XDG_DATA_HOME": str(tmp_path / "data")}
    script = "set -e\n" + tour_block()
    proc = subprocess.Popen(["bash", "-c", script], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=TOUR_SECONDS)  # until the server, killed by the tour, has exited too
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # whatever a failed tour left running
        except ProcessLookupError:
            pass
    assert proc.returncode == 0, out
    assert (tmp_path / "frog.png").stat().st_size > 0, out
    assert len(list((tmp_path / "frames").glob("frame_*.png"))) == 30, out
    recordings = tmp_path / "data" / "cube3" / "recordings"
    assert f"recording time series in {recordings} (kept after shutdown)" in out, out
    assert "20 of 20 steps recorded" in out and f"on the server in {recordings / 'live.ome.zarr'} (kept)" in out, out
    assert (recordings / "live.ome.zarr").is_dir(), out
    assert "cube3 datasets: deleted frog" in out and "cube3 server shutting down" in out, out
    assert "step 3 acknowledged" not in out, out  # a summary, not a line per step
