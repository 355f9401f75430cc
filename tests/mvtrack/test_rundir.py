import subprocess
import sys

import pytest

from mvtrack.rundir import RunDir, RunLockedError


def test_update_merges_sections(tmp_path):
    with RunDir(tmp_path / "run") as rd:
        rd.update(recon={"frames": {"0": "done"}}, scene="s")
        rd.update(recon={"seconds": 1.5})
        st = rd.state()
    assert st["recon"] == {"frames": {"0": "done"}, "seconds": 1.5} and st["scene"] == "s"


def test_second_process_is_refused_while_locked(tmp_path):
    code = ("import sys; from mvtrack.rundir import RunDir, RunLockedError\n"
            "try:\n    RunDir(sys.argv[1])\nexcept RunLockedError as e:\n    print(e); sys.exit(3)\n")
    with RunDir(tmp_path / "run"):
        out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "run")], capture_output=True, text=True)
        assert out.returncode == 3 and "another mvtrack process" in out.stdout
    # released: a new process gets it
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "run")], capture_output=True, text=True)
    assert out.returncode == 0


def test_lock_of_a_killed_process_is_released(tmp_path):
    holder = subprocess.Popen([sys.executable, "-c",
                               "import sys, time; from mvtrack.rundir import RunDir; r = RunDir(sys.argv[1]);"
                               " print('locked', flush=True); time.sleep(60)", str(tmp_path / "run")],
                              stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "locked"
    with pytest.raises(RunLockedError):
        RunDir(tmp_path / "run")
    holder.kill()
    holder.wait()
    RunDir(tmp_path / "run").close()  # no stale lock after SIGKILL
