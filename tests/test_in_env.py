"""scripts/in-env keeps the caller's world: /tmp, $HOME and the working directory are the machine's, and an
output folder that would land inside the Debian 13 root is refused with the reason.

The suite itself runs inside scripts/in-env. On Debian 13 (or the container) that is the machine itself; on
Debian 12 it is the cached trixie root, and the machine's own tree is /proc/PID/root of the process that
started scripts/in-env (the nearest ancestor outside the root): a file the command wrote is looked for there,
and the Debian 12 path is run for real by starting scripts/in-env in that process's mount namespace (nsenter).
"""

from __future__ import annotations

import os
import subprocess
import uuid
from pathlib import Path

import pytest
from conftest import REPO, clean_env

IN_ENV = REPO / "scripts" / "in-env"


def _outside_pid() -> int | None:
    """The nearest ancestor process whose root is not this process's (the caller of scripts/in-env on Debian
    12), or None (Debian 13: the suite runs on the machine itself)."""
    mine = os.stat("/")
    pid = os.getppid()
    while pid > 1:
        try:
            st = os.stat(f"/proc/{pid}/root/")
            if (st.st_dev, st.st_ino) != (mine.st_dev, mine.st_ino):
                return pid
            status = Path(f"/proc/{pid}/status").read_text()
        except OSError:
            return None
        pid = int(next(line for line in status.splitlines() if line.startswith("PPid:")).split()[1])
    return None


OUTSIDE = _outside_pid()


def _machine(path: Path) -> Path:
    """Where the machine (not this process's root) keeps `path`: the path itself on Debian 13."""
    return path if OUTSIDE is None else Path(f"/proc/{OUTSIDE}/root") / path.relative_to("/")


def _machine_debian() -> str:
    try:
        return _machine(Path("/etc/debian_version")).read_text().strip()
    except OSError:
        return ""


@pytest.mark.subprocess
def test_tmp_home_and_the_working_directory_are_the_machines(tmp_path):
    """A file written to /tmp and to $HOME through scripts/in-env is on the machine, and the command runs in
    the caller's working directory. Inside the trixie root this checks the mounts of the in-env that started
    the suite; on Debian 13 it holds trivially, and is checked all the same."""
    tag = f"in-env-test-{uuid.uuid4().hex}"
    home = Path(os.environ.get("HOME", "/root"))
    targets = [Path("/tmp") / tag, home / tag]
    try:
        proc = subprocess.run([str(IN_ENV), "sh", "-c", f'echo tmp > /tmp/{tag}; echo home > "$HOME/{tag}"; pwd'],
                              cwd=tmp_path, capture_output=True, text=True, timeout=300, env=clean_env())
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.strip() == str(tmp_path.resolve())  # the caller's working directory, not the checkout
        assert _machine(targets[0]).read_text() == "tmp\n"
        assert _machine(targets[1]).read_text() == "home\n"
    finally:
        for t in targets:
            t.unlink(missing_ok=True)


@pytest.mark.subprocess
@pytest.mark.skipif(OUTSIDE is None or not _machine_debian().startswith("12"),
                    reason="not inside scripts/in-env's trixie root on a Debian 12 machine")
def test_debian12_mounts_the_callers_folders_and_refuses_the_rest():
    """The machine's scripts/in-env (its Debian 12 path: unshare and chroot into the trixie root), started in
    the caller's mount namespace in a working directory outside the checkout, /tmp and $HOME: a relative
    path, /tmp and $HOME land on the machine; run.py refuses --out under /srv, which only the root would hold,
    with the reason."""
    tag = f"in-env-test-{uuid.uuid4().hex}"
    work = Path("/var/tmp") / tag  # on the machine; mounted into the root only as the working directory
    _machine(work).mkdir(parents=True)
    home = Path("/root")
    lost = Path("/srv") / tag / "run"

    def machine_in_env(*cmd: str) -> subprocess.CompletedProcess:
        return subprocess.run(["nsenter", "-t", str(OUTSIDE), "-m", "--", "/usr/bin/env", "-C", str(work),
                               "PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin",
                               f"HOME={home}", str(IN_ENV), *cmd],
                              capture_output=True, text=True, timeout=600, env=clean_env())

    try:
        proc = machine_in_env("sh", "-c", f'echo cwd > here.txt; echo tmp > /tmp/{tag}; echo home > "$HOME/{tag}"; '
                                          "pwd; cat /etc/debian_version")
        assert proc.returncode == 0, proc.stderr
        cwd, version = proc.stdout.split()
        assert cwd == str(work) and version.startswith("13")  # inside the trixie root
        assert _machine(work / "here.txt").read_text() == "cwd\n"
        assert _machine(Path("/tmp") / tag).read_text() == "tmp\n"
        assert _machine(home / tag).read_text() == "home\n"
        proc = machine_in_env("python3", str(REPO / "run.py"), str(REPO / "scenes" / "coarse.toml"), "--out",
                              str(lost), "--quiet")
        assert proc.returncode == 3, proc.stderr
        assert f"{lost} is not on this machine but inside the Debian 13 root of scripts/in-env" in proc.stderr
        assert "choose a folder under one of them" in proc.stderr
        assert not _machine(lost).exists()
    finally:
        for p in (work / "here.txt", Path("/tmp") / tag, home / tag):
            _machine(p).unlink(missing_ok=True)
        _machine(work).rmdir()


def test_the_host_dirs_decide_what_is_refused(monkeypatch, tmp_path):
    """outputs.outside_host_dirs: a path under a listed folder (itself included) is the machine's; a path
    elsewhere is refused naming the root and the listed folders; nothing listed (not in a root): nothing
    refused."""
    from impact_fenicsx.run.outputs import outside_host_dirs

    monkeypatch.delenv("IMPACT_FENICSX_HOST_DIRS", raising=False)
    assert outside_host_dirs(Path("/srv/x")) is None
    monkeypatch.setenv("IMPACT_FENICSX_HOST_DIRS", f"{tmp_path}:/work/main")
    monkeypatch.setenv("IMPACT_FENICSX_ROOT_DIR", "/var/cache/r")
    assert outside_host_dirs(tmp_path) is None and outside_host_dirs(tmp_path / "a" / "b") is None
    reason = outside_host_dirs(Path("/srv/x"))
    assert reason.startswith("/srv/x is not on this machine but inside the Debian 13 root of scripts/in-env "
                             "(/var/cache/r/srv/x)")
    assert f"only {tmp_path}, /work/main are mounted there" in reason
    assert outside_host_dirs(Path("/work/mainly")) is not None  # a prefix of the name is not a parent
