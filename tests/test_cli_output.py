"""policy-solve's output files (-o, --plot): what is already at the path is never harmed.

A device or FIFO is written through, a symbolic link is followed, a regular file is replaced
atomically with the umask's mode (or its own mode), anything else is refused with one line
(exit 2) before any solving or writing.
"""
from __future__ import annotations

import json
import os
import stat
import threading

import pytest

from policy_solver.cli import main
from policy_solver.formation import paper_model
from policy_solver.policy_file import load_policy, policy_from_json

QUICK = ["--horizon", "2", "--restarts", "1", "--no-progress"]


def run(capsys, *argv):
    code = main(list(argv) + QUICK)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def char_device(tmp_path):
    """A character device to write to: a private /dev/null twin when root may make one (so a
    regression cannot replace the machine's /dev/null), else /dev/null itself (an unprivileged
    process cannot replace it)."""
    if os.geteuid() == 0:
        p = tmp_path / "null"
        os.mknod(p, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        return p
    return "/dev/null"


def test_character_device_is_written_through(capsys, char_device, tmp_path):
    code, out, err = run(capsys, "-o", str(char_device), "--json")
    assert code == 0, err
    assert stat.S_ISCHR(os.stat(char_device).st_mode)
    assert json.loads(out)["output"] == str(char_device)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []     # no temporary left


def test_symlink_is_followed_and_kept(capsys, tmp_path):
    real = tmp_path / "real.json"
    real.write_text("old")
    os.chmod(real, 0o640)
    link = tmp_path / "link.json"
    link.symlink_to(real)
    code, _, err = run(capsys, "-o", str(link))
    assert code == 0, err
    assert link.is_symlink() and os.readlink(link) == str(real)
    pol, meta = load_policy(real, paper_model(3))
    assert meta["horizon"] == 2
    assert stat.S_IMODE(real.stat().st_mode) == 0o640                  # a replaced file keeps its mode


def test_dangling_symlink_creates_its_target(capsys, tmp_path):
    link = tmp_path / "link.json"
    link.symlink_to(tmp_path / "new.json")
    code, _, err = run(capsys, "-o", str(link))
    assert code == 0, err
    assert link.is_symlink() and (tmp_path / "new.json").is_file()


def test_fifo_is_written_through(capsys, tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()), daemon=True)
    reader.start()
    code, _, err = run(capsys, "-o", str(fifo))
    reader.join(10)
    assert code == 0, err
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    pol, meta = policy_from_json(json.loads(got[0]), paper_model(3))
    assert meta["horizon"] == 2 and pol.n_agents == 3


@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_new_files_follow_the_umask(capsys, tmp_path, mask, mode):
    old = os.umask(mask)
    try:
        code, _, err = run(capsys, "-o", str(tmp_path / "p.json"), "--plot", str(tmp_path / "t.png"))
    finally:
        os.umask(old)
    assert code == 0, err
    assert stat.S_IMODE((tmp_path / "p.json").stat().st_mode) == mode
    assert stat.S_IMODE((tmp_path / "t.png").stat().st_mode) == mode


def _refused(capsys, tmp_path, monkeypatch, argv, needle):
    import policy_solver.cli as cli

    def no_solve(*a, **k):
        raise AssertionError("solved although the output path is unusable")
    monkeypatch.setattr(cli, "run_solver", no_solve)
    code, out, err = run(capsys, *argv)
    assert code == 2, err
    assert out == "" and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert needle in err, err


@pytest.mark.parametrize("plot, needle", [
    ("/nonexistent/x.png", "/nonexistent"),
    ("x.txt", "'txt'"),
    ("DIR", "is a directory"),
])
def test_bad_plot_path_exits_2_before_solving_or_writing(capsys, tmp_path, monkeypatch, plot, needle):
    plot = str(tmp_path) if plot == "DIR" else (str(tmp_path / plot) if plot == "x.txt" else plot)
    out_file = tmp_path / "p.json"
    _refused(capsys, tmp_path, monkeypatch, ["-o", str(out_file), "--plot", plot], "--plot")
    assert not out_file.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize("target, needle", [
    ("DIR", "is a directory"),
    ("/nonexistent/p.json", "does not exist"),
    ("", "empty file name"),
])
def test_bad_output_path_exits_2_before_solving(capsys, tmp_path, monkeypatch, target, needle):
    target = str(tmp_path) if target == "DIR" else target
    _refused(capsys, tmp_path, monkeypatch, ["-o", target], needle)


def test_block_device_is_refused(capsys, tmp_path, monkeypatch):
    if os.geteuid() != 0:
        pytest.skip("making a block device node needs root")
    dev = tmp_path / "blk"
    os.mknod(dev, stat.S_IFBLK | 0o600, os.makedev(7, 255))
    _refused(capsys, tmp_path, monkeypatch, ["-o", str(dev)], "block device")
    assert stat.S_ISBLK(os.stat(dev).st_mode)


def test_plot_and_output_must_differ(capsys, tmp_path, monkeypatch):
    p = str(tmp_path / "same.png")
    _refused(capsys, tmp_path, monkeypatch, ["-o", p, "--plot", p], "same file")
