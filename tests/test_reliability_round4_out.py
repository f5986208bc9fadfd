"""Issue 34, round 4: outputs never replace what is not ours. Every output path of every command is a regular file
or a new name (a folder or a new name for ``--out``) with its format's extension, refused in one line before any
work otherwise; the atomic writer never ``os.replace``-s anything but a regular file; staging happens in a private
folder the command created and removes; errors name the target, never a staging name.

No test here writes at a real device: FIFOs, sockets and links are made under ``tmp_path``."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import socket
import stat
import tempfile
from pathlib import Path

import pytest

from flexsat.cli.main import main

FAST = "[model]\nmt = 4\nnt = 2\nmodes = 2\n[simulation]\nt_final = 1\nmethod = 'linear'\n"
CAMPAIGN = FAST + "[dispersions]\n\"maneuver.angle_deg\" = { dist = \"uniform\", low = 8.0, high = 12.0 }\n"


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def _entries(root: Path) -> dict[str, tuple]:
    """Every entry under ``root`` (links not followed): its kind, and a file's bytes or a link's target."""
    out = {}
    for p in sorted(root.rglob("*")):
        st = os.lstat(p)
        if stat.S_ISLNK(st.st_mode):
            out[str(p.relative_to(root))] = ("link", os.readlink(p))
        elif stat.S_ISREG(st.st_mode):
            out[str(p.relative_to(root))] = ("file", p.read_bytes())
        else:
            out[str(p.relative_to(root))] = (stat.S_IFMT(st.st_mode),)
    return out


@contextlib.contextmanager
def _made(path: Path, kind: str):
    """``path`` made as ``kind`` (a FIFO, a listening-less UNIX socket, a link to a file, a dangling link, a
    folder, a regular file), the socket closed after the block."""
    held = None
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "socket":
        held = socket.socket(socket.AF_UNIX)
        cwd = os.getcwd()
        os.chdir(path.parent)  # a relative name: AF_UNIX paths are limited to ~107 bytes
        try:
            held.bind(path.name)
        finally:
            os.chdir(cwd)
    elif kind == "link":
        (path.parent / "linked.bin").write_bytes(b"the user's file")
        path.symlink_to(path.parent / "linked.bin")
    elif kind == "dangling":
        path.symlink_to(path.parent / "nowhere" / "x")
    elif kind == "folder":
        path.mkdir()
        (path / "inside.txt").write_text("the user's")
    elif kind == "file":
        path.write_bytes(b"old")
    try:
        yield path
    finally:
        if held is not None:
            held.close()


def _no_work(monkeypatch) -> None:
    """Any command's work fails the test: a refusal must come before it."""
    import flexsat.app.run as run
    import flexsat.structure.convergence as convergence
    import flexsat.structure.modes as modes
    import flexsat.structure.sweep as sweep

    def work(*a, **k):
        raise AssertionError("the command worked before refusing its output")

    for module, name in ((run, "run_scenario"), (run, "designed_controller"), (sweep, "sweep"),
                         (convergence, "convergence_study"), (modes, "solve_global_modes")):
        monkeypatch.setattr(module, name, work)


# ------------------------------------------------------------------ 1. file outputs: a new name or a regular file

FILE_OPTIONS = [
    (["margins", "--plot"], ".png"),
    (["modes", "--mt", "3", "--nt", "3", "--count", "2", "--rerun"], ".rrd"),
    (["simulate", "s.toml", "--out", "o", "--rerun"], ".rrd"),
    (["statespace", "--mt", "3", "--nt", "3", "--out"], ".npz"),
    (["statespace", "--mt", "3", "--nt", "3", "--out"], ".mat"),
]
KINDS = ["fifo", "socket", "link", "dangling", "folder"]


@pytest.mark.parametrize("args,suffix", FILE_OPTIONS, ids=lambda v: v if isinstance(v, str) else v[0])
@pytest.mark.parametrize("kind", KINDS)
def test_a_file_output_that_is_no_regular_file_is_refused_before_any_work(args, suffix, kind, tmp_path, capsys,
                                                                           monkeypatch):
    """As root, `margins --plot /dev/null` turned the null device into a 134 kB PNG: os.replace replaces any
    FIFO, device, socket or link at the output path. Now one line naming the option, the path and what is
    allowed, exit 2, nothing done and the thing at the path as it was."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(FAST)
    _no_work(monkeypatch)
    with _made(tmp_path / f"x{suffix}", kind) as target:
        before = _entries(tmp_path)
        assert main([*args, str(target)]) == 2
        err = _one_line(capsys)
        assert f"argument {args[-1]}" in err and str(target) in err and "a regular file or a new name" in err
        assert _entries(tmp_path) == before


@pytest.mark.parametrize("args,suffix", FILE_OPTIONS, ids=lambda v: v if isinstance(v, str) else v[0])
@pytest.mark.parametrize("name", ["mine.toml", "x", "x.txt", "x.csv", ".rrd"])
def test_a_file_output_takes_only_its_format_s_extension(args, suffix, name, tmp_path, capsys, monkeypatch):
    """`flexsat margins --plot mine.toml` overwrote the user's scenario with a PNG: each file option now takes only
    its format's extension, refused in one line before any work."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(FAST)
    (tmp_path / "mine.toml").write_text("[maneuver]\nangle_deg = 10\n")
    _no_work(monkeypatch)
    before = _entries(tmp_path)
    assert main([*args, name]) == 2
    err = _one_line(capsys)
    assert f"argument {args[-1]}" in err and repr(name) in err and "ending in" in err
    assert _entries(tmp_path) == before


def test_margins_plot_writes_a_png_over_a_regular_file_and_leaves_no_staging(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bode.png").write_bytes(b"an older plot")
    assert main(["margins", "--plot", "bode.png"]) == 0
    assert (tmp_path / "bode.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bode.png"]


# ------------------------------------------------------------------ 1b. folder outputs and the files in them

FOLDER_COMMANDS = [
    ["sweep", "length", "--start", "4", "--stop", "5", "--points", "2", "--mt", "3", "--nt", "3"],
    ["convergence", "--orders", "2", "--mt-values", "3", "--nt-values", "3", "--ref-mt", "4", "--ref-nt", "3"],
    ["simulate", "s.toml"],
    ["compare", "s.toml"],
    ["campaign", "c.toml", "--runs", "2"],
    ["campaign", "c.toml", "--runs", "2", "--run", "1"],
]


@pytest.mark.parametrize("args", FOLDER_COMMANDS, ids=lambda a: "-".join(a[:1] + a[-2:-1]))
@pytest.mark.parametrize("kind", ["fifo", "socket", "link", "dangling", "file"])
def test_an_output_folder_that_is_no_folder_is_refused_before_any_work(args, kind, tmp_path, capsys, monkeypatch):
    """A link as --out was followed (the results written into its target); a FIFO or a file was found only when
    the results were moved in, after the work."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(FAST)
    (tmp_path / "c.toml").write_text(CAMPAIGN)
    _no_work(monkeypatch)
    import flexsat.app.scenario as scenario

    monkeypatch.setattr(scenario, "load_scenario", lambda *a, **k: pytest.fail("read the scenario first"))
    if kind == "link":  # a link to a folder: followed, the results went into the folder it names
        (tmp_path / "elsewhere").mkdir()
        (tmp_path / "o").symlink_to(tmp_path / "elsewhere")
    with contextlib.nullcontext() if kind == "link" else _made(tmp_path / "o", kind):
        before = _entries(tmp_path)
        assert main([*args, "--out", "o"]) == 2
        err = _one_line(capsys)
        assert "argument --out" in err and "'o'" in err and "a folder or a new name" in err
        assert _entries(tmp_path) == before


@pytest.mark.parametrize("args,name", [
    (FOLDER_COMMANDS[0], "sweep.png"), (FOLDER_COMMANDS[1], "convergence.json"), (FOLDER_COMMANDS[2], "summary.json"),
    (FOLDER_COMMANDS[2], "timeseries.npz"), (FOLDER_COMMANDS[3], "torque.png"), (FOLDER_COMMANDS[3], "s/summary.json"),
    (FOLDER_COMMANDS[4], "runs.csv"), (FOLDER_COMMANDS[4], "histograms.png"), (FOLDER_COMMANDS[5], "timeseries.npz"),
], ids=lambda v: v if isinstance(v, str) else v[0])
@pytest.mark.parametrize("kind", ["fifo", "link", "folder"])
def test_a_file_the_command_writes_in_its_folder_is_checked_before_any_work(args, name, kind, tmp_path, capsys,
                                                                             monkeypatch):
    """A FIFO (or a link) at `--out o`'s sweep.png was replaced by the figure; now the command refuses before it
    works, naming --out and the file."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(FAST)
    (tmp_path / "c.toml").write_text(CAMPAIGN)
    if args[0] != "compare":
        _no_work(monkeypatch)  # compare reads its scenarios first: it must know their folders' names
    target = tmp_path / "o" / name
    target.parent.mkdir(parents=True)
    with _made(target, kind):
        before = _entries(tmp_path)
        assert main([*args, "--out", "o"]) == 2
        err = _one_line(capsys)
        assert "--out o" in err and str(Path("o") / name) in err and "or a new name" in err
        assert _entries(tmp_path) == before


def test_a_link_on_the_way_to_a_file_in_the_folder_is_refused(tmp_path, capsys, monkeypatch):
    """compare writes o/NAME/summary.json: a link at o/NAME would carry the run's files elsewhere."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(FAST)
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "s").symlink_to(tmp_path / "elsewhere")
    _no_work(monkeypatch)
    assert main(["compare", "s.toml", "--out", "o"]) == 2
    assert "o/s is a symbolic link, not a folder" in _one_line(capsys)
    assert list((tmp_path / "elsewhere").iterdir()) == []


# ------------------------------------------------------------------ 1c. the atomic writer itself (defence in depth)


@pytest.mark.parametrize("kind", KINDS)
def test_the_atomic_writer_never_replaces_what_is_not_a_regular_file(kind, tmp_path):
    from flexsat.common.io import write_atomic

    called = []
    with _made(tmp_path / "x.png", kind) as target:
        before = _entries(tmp_path)
        with pytest.raises(OSError) as info:
            write_atomic(target, lambda p: called.append(p.write_bytes(b"png")))
        assert info.value.filename == str(target) and "a regular file or a new name" in info.value.strerror
        assert called == [] and _entries(tmp_path) == before


@pytest.mark.parametrize("kind", ["fifo", "link", "folder"])
def test_the_atomic_writer_checks_again_just_before_the_replace(kind, tmp_path):
    """Something made at the target while the file was being written is not replaced either."""
    from flexsat.common.io import write_atomic

    target = tmp_path / "m.npz"

    def writer(p):
        p.write_bytes(b"data")
        _made(target, kind).__enter__()

    with pytest.raises(OSError) as info:
        write_atomic(target, writer)
    assert info.value.filename == str(target)
    assert not stat.S_ISREG(os.lstat(target).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["m.npz"] + (["linked.bin"] if kind == "link" else []))


def test_the_atomic_writer_stages_in_a_private_folder_it_removes_with_what_the_writer_left(tmp_path):
    """The staging file was a mkstemp name beside the target: a writer that appends an extension (numpy.savez on a
    name without .npz) or leaves a side file left it there for ever."""
    import numpy as np

    from flexsat.common.io import write_atomic

    def writer(p):
        assert p.name == "m.npz" and p.parent.parent == tmp_path and p.parent.name.startswith(".m.npz.")
        np.savez(p, a=np.arange(3))
        np.savez(p.with_suffix(".bak"), a=np.arange(3))  # savez appends .npz: m.bak.npz, a stray
        (p.parent / "lock").write_text("")

    write_atomic(tmp_path / "m.npz", writer)
    assert [p.name for p in tmp_path.iterdir()] == ["m.npz"]
    assert np.load(tmp_path / "m.npz")["a"].tolist() == [0, 1, 2]
    mode = stat.S_IMODE(os.stat(tmp_path / "m.npz").st_mode)
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask


@pytest.mark.parametrize("kind", ["fifo", "link", "folder"])
def test_staged_outputs_refuse_a_target_that_is_no_regular_file_and_move_nothing(kind, tmp_path):
    from flexsat.common.io import StagedOutputs

    out = tmp_path / "o"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    target = out / "timeseries.npz"
    with pytest.raises(OSError) as info, StagedOutputs(out) as staged:
        (staged / "summary.json").write_text('{"new": 1}')
        (staged / "timeseries.npz").write_bytes(b"new")
        _made(target, kind).__enter__()  # appears while the results are being written
    assert info.value.filename == str(target)
    assert (out / "summary.json").read_text() == "{}"  # nothing moved: all or none
    assert not stat.S_ISREG(os.lstat(target).st_mode)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("kind", ["fifo", "link", "folder"])
def test_staged_outputs_refuse_a_file_outside_the_folder_that_is_no_regular_file(kind, tmp_path):
    from flexsat.common.io import StagedOutputs

    with _made(tmp_path / "x.rrd", kind) as target:
        before = _entries(tmp_path)
        with pytest.raises(OSError) as info, StagedOutputs(tmp_path / "o") as staged:
            staged.file(target)
        assert info.value.filename == str(target) and _entries(tmp_path) == before


def test_staged_outputs_refuse_a_link_as_the_folder(tmp_path):
    from flexsat.common.io import StagedOutputs

    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "o").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(OSError, match="symbolic link"):
        StagedOutputs(tmp_path / "o")
    assert list((tmp_path / "elsewhere").iterdir()) == [] and len(list(tmp_path.iterdir())) == 2


# ------------------------------------------------------------------ 3. campaign --overwrite: a private folder


@pytest.fixture()
def campaign_folder(tmp_path):
    """A complete 3-run campaign folder written by hand (spec, runs.csv, campaign.json): no cluster."""
    from flexsat.app.campaign import Campaign
    from flexsat.app.scenario import load_scenario
    from flexsat.cli.campaign import SPEC, _csv_text

    path = tmp_path / "mc.toml"
    path.write_text(CAMPAIGN)
    campaign = Campaign(load_scenario(path), 3, 0)
    out = tmp_path / "c"
    out.mkdir()
    (out / SPEC).write_text(json.dumps(campaign.fingerprint()))
    rows = [{"run": k, "status": "ok", "error": "", "maneuver.angle_deg": 10.0,
             **{c: 0.5 for c in campaign.columns[4:]}} for k in range(3)]
    (out / "runs.csv").write_text(_csv_text(rows, campaign.columns))
    (out / "campaign.json").write_text("{}\n")
    return path, out


def _in_process(monkeypatch, seen=None):
    """The campaign's runs in this process (no cluster): each row appended as _stream appends it."""
    import flexsat.cli.campaign as cc

    def stream(campaign, done, path, columns, args, run_rows):
        if seen is not None:
            seen.append(path)
        rows = run_rows(campaign, [k for k in range(campaign.runs) if k not in done])
        with path.open("a") as fh:
            for row in rows:
                fh.write(cc._line(row, columns))
                done[row["run"]] = row

    monkeypatch.setattr(cc, "_stream", stream)


def test_overwrite_never_deletes_the_user_s_folder_at_its_old_fixed_staging_name(campaign_folder, monkeypatch):
    """`--overwrite` worked in a fixed `.NAME.overwrite` beside --out and rmtree'd it at the end: a user's folder of
    that name was deleted. Now its staging is a private folder it created, and only that is removed."""
    path, out = campaign_folder
    mine = out.parent / f".{out.name}.overwrite"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    seen = []
    _in_process(monkeypatch, seen)
    assert main(["campaign", str(path), "--runs", "2", "--seed", "5", "--out", str(out), "--overwrite"]) == 0
    assert (mine / "notes.txt").read_text() == "mine" and [p.name for p in mine.iterdir()] == ["notes.txt"]
    assert seen[0].parent != mine and seen[0].parent.parent == out.parent and not seen[0].parent.exists()
    assert json.loads((out / "campaign-spec.json").read_text())["seed"] == 5
    assert len((out / "runs.csv").read_text().splitlines()) == 3
    assert sorted(p.name for p in out.parent.iterdir() if p.name.startswith(".")) == [mine.name]


def test_overwrite_never_follows_a_link_at_its_old_fixed_staging_name(campaign_folder, monkeypatch):
    """A link `.NAME.overwrite -> elsewhere` was followed: the new campaign's spec and rows were written in
    `elsewhere`."""
    path, out = campaign_folder
    elsewhere = out.parent / "elsewhere"
    elsewhere.mkdir()
    (out.parent / f".{out.name}.overwrite").symlink_to(elsewhere)
    _in_process(monkeypatch)
    assert main(["campaign", str(path), "--runs", "2", "--seed", "5", "--out", str(out), "--overwrite"]) == 0
    assert list(elsewhere.iterdir()) == [] and (out.parent / f".{out.name}.overwrite").is_symlink()
    assert json.loads((out / "campaign-spec.json").read_text())["seed"] == 5


def test_an_interrupted_overwrite_removes_its_private_folder_and_keeps_the_old_campaign(campaign_folder,
                                                                                        monkeypatch, capsys):
    import flexsat.cli.campaign as cc

    path, out = campaign_folder
    before = _entries(out.parent)

    def interrupted(campaign, done, path, *a):
        assert path.exists()  # the private folder holds the spec and the (empty) rows by now
        raise KeyboardInterrupt

    monkeypatch.setattr(cc, "_stream", interrupted)
    assert main(["campaign", str(path), "--runs", "2", "--seed", "5", "--out", str(out), "--overwrite"]) == 130
    assert _entries(out.parent) == before  # the old campaign whole, no staging folder left


def test_an_overwrite_s_failure_names_the_output_folder_not_its_private_one(campaign_folder, monkeypatch, capsys):
    import flexsat.cli.campaign as cc

    path, out = campaign_folder

    def full(campaign, done, path, *a):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(cc, "_stream", full)
    assert main(["campaign", str(path), "--runs", "2", "--seed", "5", "--out", str(out), "--overwrite"]) == 2
    err = _one_line(capsys)
    assert f"{out / 'runs.csv'}:" in err and ".overwrite" not in err
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]


# ------------------------------------------------------------------ 4. staging names never in errors


def test_a_long_output_name_is_written_and_no_staging_name_is_shown(tmp_path, capsys, monkeypatch):
    """A 250-character name plus the staging prefix and suffix overflowed the 255-byte limit, and the error named
    the staging file (`.aaa...npz.q92276dr.npz: File name too long`)."""
    monkeypatch.chdir(tmp_path)
    name = "a" * 250 + ".npz"
    assert main(["statespace", "--mt", "3", "--nt", "3", "--out", name]) == 0
    assert [p.name for p in tmp_path.iterdir()] == [name]
    capsys.readouterr()  # the written run's warning: (3, 3) does not resolve its 12 modes
    too_long = "b" * 260 + ".npz"
    assert main(["statespace", "--mt", "3", "--nt", "3", "--out", too_long]) == 2
    err = _one_line(capsys)
    assert f" {too_long}:" in err and "." + too_long not in err and [p.name for p in tmp_path.iterdir()] == [name]


def test_a_writer_s_error_names_the_target_not_the_staging_path(tmp_path):
    from flexsat.common.io import StagedOutputs, write_atomic

    def refuse(p):
        raise ValueError(f"cannot write {p}")

    with pytest.raises(ValueError) as info:
        write_atomic(tmp_path / "m.npz", refuse)
    assert str(info.value) == f"cannot write {tmp_path / 'm.npz'}"
    with pytest.raises(ValueError) as info, StagedOutputs(tmp_path / "o") as staged:  # a figure in a folder
        write_atomic(staged / "sweep.png", refuse)
    assert str(info.value) == f"cannot write {tmp_path / 'o' / 'sweep.png'}"
    with pytest.raises(ValueError) as info, StagedOutputs(tmp_path / "o") as staged:  # a recording elsewhere
        write_atomic(staged.file(tmp_path / "r" / "x.rrd"), refuse)
    assert str(info.value) == f"cannot write {tmp_path / 'r' / 'x.rrd'}"
    assert not [p for p in tmp_path.rglob(".*")]


# ------------------------------------------------------------------ property test: names and kinds

hypothesis = pytest.importorskip("hypothesis")
st = hypothesis.strategies

NAMES = st.tuples(st.text(alphabet="ab.-_ 1", min_size=0, max_size=12),
                  st.sampled_from([".png", ".PNG", ".toml", "", ".png.bak", ".npz", ".png "]))
PATH_KINDS = st.sampled_from(["absent", "file", "fifo", "link", "dangling", "folder"])


@hypothesis.settings(max_examples=150, deadline=None)
@hypothesis.given(name=NAMES, kind=PATH_KINDS)
def test_margins_plot_accepts_exactly_new_names_and_regular_files_ending_in_png(name, kind):
    """For any name and any kind of thing at it: `margins --plot` parses iff the name ends in .png and the path is
    absent or a regular file, and a refusal is one line naming --plot; the atomic writer, given the same path,
    replaces it iff it is absent or a regular file; either way nothing else in the folder changes (no staging
    left)."""
    from flexsat.cli.main import UsageError, build_parser
    from flexsat.common.io import write_atomic

    text = "".join(name)
    hypothesis.assume(text not in ("", ".", "..") and text != "linked.bin")
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        path = root / text
        if kind != "absent":
            _made(path, kind).__enter__()
        before = _entries(root)
        writable = kind in ("absent", "file")
        wanted = bool(text.strip()) and Path(text).suffix == ".png"
        try:
            args = build_parser().parse_args(["margins", "--plot", str(path)])
        except UsageError as exc:
            assert not (writable and wanted), exc
            assert "\n" not in str(exc) and "argument --plot" in str(exc)
        else:
            assert writable and wanted and args.plot == str(path)
        assert _entries(root) == before
        try:
            write_atomic(path, lambda p: p.write_bytes(b"new"))
        except OSError as exc:
            assert not writable and exc.filename == str(path)
            assert _entries(root) == before
        else:
            assert writable
            assert _entries(root) == {**before, text: ("file", b"new")}
