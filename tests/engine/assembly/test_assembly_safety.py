"""Nothing is lost through an assembly: part names that cannot escape the study, inputs that are
never written over, sizes estimated before any work, CalculiX stopped by a signal, the folders of
killed runs cleaned up, and messages that say what happened. Each runs the engine's command line
(``python -m core run``) as a user would, or the engine function that decides."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from core.assembly import config as assembly_config
from core.assembly.result import part_folder
from core.reference.calculix import null_motion
from core.reference.datums import resolve_points
from core.runtime import owners
from core.study.folders import staging_folder

ROOT = Path(__file__).resolve().parents[3]
PRESET = ROOT / "presets" / "hinge_on_panel.toml"
TEXT = PRESET.read_text()
FOUR_GB = 4 * 1024**3


def engine(*args, cwd, env=None, limit=None, timeout=300):
    """``python -m core ARGS`` in ``cwd`` (the repository on its path), with an address-space limit."""
    def cap():
        import resource
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    return subprocess.run([sys.executable, "-m", "core", *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}, timeout=timeout,
                          preexec_fn=cap if limit else None)


def preset(tmp_path, old, new, name="p.toml"):
    assert old in TEXT, old
    path = tmp_path / name
    path.write_text(TEXT.replace(old, new, 1))
    return path


def refused(proc, message):
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert message in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


def tree(folder):
    return sorted(str(p.relative_to(folder)) for p in Path(folder).rglob("*"))


# ---------------------------------------------------------------- 1. part names


@pytest.mark.parametrize("bad", ["{victim}", "../../escaped", "..", "x" * 300, ".hidden", "with space", "a/b", ""])
def test_a_part_name_that_is_not_a_short_identifier_is_refused_before_any_work(tmp_path, bad):
    victim = tmp_path / "victim"
    name = bad.format(victim=victim)
    work = tmp_path / "work"
    work.mkdir()
    proc = engine("run", preset(work, 'name = "plate"', f'name = "{name}"'), "--out", "out", "--samples", "50",
                  cwd=work)
    refused(proc, "needs a 'name'" if not name else "cannot name a part")
    if name:
        assert "letters, digits, '_', '-' and '.' (not first), at most 64 characters" in proc.stderr
    assert tree(work) == ["p.toml"] and not victim.exists() and not (tmp_path / "escaped").exists()


def test_part_names_that_differ_only_in_case_are_refused():
    data = {"parts": [{"name": "Plate", "mesh": "builtin:hinge_plate"}, {"name": "plate", "mesh": "builtin:hinge_plate"}],
            "assembly": {"locators": [{"part": "Plate", "point": [0, 0, 0]}],
                         "joints": [{"parts": ["Plate", "plate"], "point": [0, 0, 0]}]}}
    with pytest.raises(ValueError, match="the name 'plate' and 'Plate' differ only in case"):
        assembly_config.from_dict(data)


def test_a_part_folder_is_built_from_a_checked_name_inside_the_study(tmp_path):
    assert part_folder(tmp_path, "plate-1.v2") == tmp_path / "parts" / "plate-1.v2"
    for bad in ("..", "../x", "/etc", "a/b"):
        with pytest.raises(ValueError, match="cannot name a part"):
            part_folder(tmp_path, bad)


# ---------------------------------------------------------------- 2. inputs inside --out


@pytest.fixture(scope="module")
def study(tmp_path_factory, ccx):
    work = tmp_path_factory.mktemp("study")
    proc = engine("run", PRESET, "--out", "res", "--samples", "200", "--variants", "2", cwd=work)
    assert proc.returncode == 0, proc.stderr
    return work / "res"


def test_a_joints_file_inside_out_is_refused_and_kept(tmp_path):
    (tmp_path / "res").mkdir()
    joints = tmp_path / "res" / "welds.csv"
    joints.write_text("x, y, z, a, b\n12.0, 12.0, -0.5, plate, panel\n")
    p = preset(tmp_path, "max_snap = 6.0", 'max_snap = 6.0\njoints_file = "res/welds.csv"')
    for extra in ([], ["--overwrite"]):
        refused(engine("run", p, "--out", "res", "--samples", "50", *extra, cwd=tmp_path),
                "--out res holds the input")
    assert joints.read_text().startswith("x, y, z")


def test_export_into_a_folder_inside_the_study_it_reads_is_refused(study):
    from core.assembly.export import export_assembly
    before = tree(study)
    (study / "parts" / "empty").mkdir()                        # an empty folder inside the study
    try:
        for target in (study / "parts" / "empty", study / "parts" / "new", study / "parts"):
            with pytest.raises(ValueError, match="lies inside the input"):
                export_assembly(study, "stl", out=target)
    finally:
        (study / "parts" / "empty").rmdir()
    assert tree(study) == before
    out, files = export_assembly(study, "stl", out=study / "stl")      # a folder of its own in it: as `fit` does
    assert "plate/nominal.stl" in files and (study / "stl" / "plate" / "nominal.stl").is_file()


# ---------------------------------------------------------------- 3. sizes


def test_a_built_in_part_meshed_too_fine_is_refused_by_its_estimate_at_once(tmp_path):
    p = preset(tmp_path, "spacing = 3.0 ", "spacing = 0.02 ")
    t0 = time.perf_counter()
    proc = engine("run", p, "--out", "out", cwd=tmp_path, limit=FOUR_GB)
    refused(proc, "this assembly is too large to run by default")
    assert time.perf_counter() - t0 < 30 and "--allow-large" in proc.stderr and "GB" in proc.stderr
    assert "nodes" in proc.stderr and not (tmp_path / "out").exists()


def test_ten_thousand_joints_get_their_duplicate_named_in_seconds_and_little_memory(tmp_path, ccx):
    welds = [(12.0, 12.0), (75.0, 10.0), (138.0, 12.0), (12.0, 72.0), (138.0, 72.0), (75.0, 78.0)]
    rows = [f"{x}, {y}, -0.5, plate, panel" for k in range(10_000) for x, y in [welds[k % 6]]]
    (tmp_path / "welds.csv").write_text("\n".join(rows) + "\n")
    start = TEXT.index("joints = [")
    text = TEXT[:start] + 'joints_file = "welds.csv"\n' + TEXT[TEXT.index("]\n", start) + 2:]
    (tmp_path / "p.toml").write_text(text)
    t0 = time.perf_counter()
    proc = engine("run", "p.toml", "--out", "out", cwd=tmp_path, limit=FOUR_GB)
    refused(proc, "joints 'welds1' and 'welds7' tie the same two nodes")
    assert time.perf_counter() - t0 < 30 and not (tmp_path / "out").exists()
    rows = [f"{x}, {y}, -0.5, plate, panel" for x, y in welds] * 4000
    (tmp_path / "welds.csv").write_text("\n".join(rows) + "\n")
    refused(engine("run", "p.toml", "--out", "out", cwd=tmp_path, limit=FOUR_GB), "more than 20000 joints")


def test_the_rigid_motion_check_of_many_rows_costs_their_number_not_its_square():
    rng = np.random.default_rng(0)
    H = rng.normal(size=(200_000, 12))              # a full SVD's U would be 320 GB
    H[:, 7] = H[:, 2] - 2 * H[:, 5]                 # one motion left free
    rank, v = null_motion(H)
    assert rank == 11
    np.testing.assert_allclose(H @ v, 0.0, atol=1e-8)
    small = rng.normal(size=(9, 12))
    assert null_motion(small)[0] == 9 and np.allclose(small @ null_motion(small)[1], 0.0, atol=1e-10)


# ---------------------------------------------------------------- 4. signals stop CalculiX


def fake_ccx(tmp_path, body):
    """An executable standing in for ccx: a shell script running ``body``."""
    path = tmp_path / "fake_ccx"
    path.write_text("#!/bin/sh\n" + textwrap.dedent(body))
    path.chmod(0o755)
    return path


def running(pid) -> bool:
    """The process exists and is not a zombie (a killed grandchild waits for init to reap it)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_a_signal_stops_a_calculix_that_never_returns_within_two_seconds(tmp_path, sig, code):
    pids = tmp_path / "pids"
    ccx = fake_ccx(tmp_path, f"""\
        echo $$ >> {pids}
        sleep 1000 &
        echo $! >> {pids}
        wait
        """)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    out = tmp_path / "out.txt"
    with open(out, "w") as fo:
        proc = subprocess.Popen([sys.executable, "-m", "core", "run", str(PRESET), "--out", "res", "--samples", "50"],
                                cwd=tmp_path, stdout=fo, stderr=subprocess.STDOUT, text=True,
                                env={**os.environ, "PYTHONPATH": str(ROOT), "PSE_CCX": str(ccx), "TMPDIR": str(tmp)})
        try:
            t0 = time.time()
            while not (pids.exists() and len(pids.read_text().split()) == 4) and time.time() - t0 < 120:
                time.sleep(0.05)                     # both ccx runs started, each with its child
            assert pids.exists(), out.read_text()
            t0 = time.perf_counter()
            proc.send_signal(sig)
            assert proc.wait(timeout=10) == code, out.read_text()
            assert time.perf_counter() - t0 < 2.0
        finally:
            if proc.poll() is None:
                proc.kill()
    for pid in map(int, pids.read_text().split()):
        assert not running(pid)
    assert "interrupted" in out.read_text() and "Traceback" not in out.read_text()
    assert tree(tmp) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["fake_ccx", "out.txt", "pids", "tmp"]


# ---------------------------------------------------------------- 5. what a killed run left


def dead_token():
    proc = subprocess.Popen(["true"])
    proc.wait()
    return owners.token(proc.pid).rsplit("-", 1)[0] + "-1"     # its PID, a start time it no longer has


def test_the_staging_folders_of_a_killed_run_are_removed_by_the_next_run_and_it_says_so(tmp_path):
    stale = tmp_path / f".pse_staging.res.{dead_token()}.abcd1234"
    (stale / "parts").mkdir(parents=True)
    (stale / "parts" / "study.npz").write_bytes(b"half written")
    old = tmp_path / f".pse_replaced.res.{dead_token()}.efgh5678"
    old.mkdir()
    live = tmp_path / f".pse_staging.res.{owners.token()}.ijkl9012"        # this process: still under way
    live.mkdir()
    mine = tmp_path / ".pse_staging.notes"                                  # not named as the tool names them
    mine.mkdir()
    notes = []
    with staging_folder(tmp_path / "res", notify=notes.append) as tmp:
        (tmp / "a.txt").write_text("x")
    assert not stale.exists() and not old.exists() and live.exists() and mine.exists()
    assert len(notes) == 2 and all("left by an earlier run that was stopped" in n for n in notes)
    assert (tmp_path / "res" / "a.txt").read_text() == "x"


def test_an_engine_run_removes_a_stale_staging_folder_beside_its_output(tmp_path, ccx):
    stale = tmp_path / f".pse_staging.res.{dead_token()}.abcd1234"
    stale.mkdir()
    proc = engine("run", PRESET, "--out", "res", "--samples", "50", "--variants", "1", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert f"removed {stale.name}" in proc.stderr and not stale.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_an_owner_token_of_another_machine_or_a_live_process_is_never_gone():
    me = owners.token()
    assert not owners.is_gone(me) and not owners.is_gone("not a token")
    other_host = "00000000" if not me.startswith("00000000") else "11111111"
    assert not owners.is_gone(other_host + me[8:].replace(str(os.getpid()), "999999", 1))
    assert owners.is_gone(dead_token())


# ---------------------------------------------------------------- 6. messages


def test_calculix_that_writes_no_results_or_is_killed_is_said_so(tmp_path, ccx):
    for body, message in (("exit 0\n", "CalculiX wrote no results (apart.frd is missing)"),
                          ("kill -9 $$\n", "CalculiX was stopped by signal 9 (SIGKILL)")):
        proc = engine("run", PRESET, "--out", "res", "--samples", "50", cwd=tmp_path,
                      env={"PSE_CCX": str(fake_ccx(tmp_path, body))})
        refused(proc, message)
        assert not (tmp_path / "res").exists()


def test_a_huge_direction_is_normalised_without_overflow():
    X = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    N = np.tile([0.0, 0.0, 1.0], (3, 1))
    for given, unit in (([0.0, 1e200, 1e200], [0.0, 2**-0.5, 2**-0.5]), ([1e-300, 0.0, 1e-300], [2**-0.5, 0, 2**-0.5])):
        d = resolve_points([{"point": [0, 0, 0], "direction": given}], X, N, {})[0]["direction"]
        np.testing.assert_allclose(d, unit, rtol=1e-15)


@pytest.mark.parametrize("old,new,message", [
    ('name = "N2"', 'name = "N1"', "two locators are named N1"),
    ('name = "K1"', 'name = "N1"', "a locator and a clamp are named N1"),
    ('name = "W2"', 'name = "W1"', "two joints are named W1"),
    ('{ name = "N1", part = "panel",', '{ part = "panel",', "a locator and a clamp are named L1"),  # L1 by default
])
def test_two_entries_with_one_name_are_refused_naming_it(tmp_path, old, new, message):
    path = preset(tmp_path, old, new)
    with pytest.raises(ValueError, match=message):
        assembly_config.load_preset(path)


def test_a_preset_with_a_byte_order_mark_is_read(tmp_path):
    from core.study.config import StudyConfig
    (tmp_path / "a.toml").write_bytes(b"\xef\xbb\xbf" + PRESET.read_bytes())
    assert isinstance(assembly_config.load_preset(tmp_path / "a.toml"), assembly_config.AssemblyConfig)
    (tmp_path / "s.toml").write_bytes(b"\xef\xbb\xbf" + (ROOT / "presets" / "worst_case.toml").read_bytes())
    assert StudyConfig.from_toml(tmp_path / "s.toml").zones.mode == "worst_case"
    assert isinstance(assembly_config.load_preset(tmp_path / "s.toml"), StudyConfig)

