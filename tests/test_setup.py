"""tools/system-packages.sh, the preflight `make` runs before pip, in a simulated machine.

PATH holds only a temp dir of shims: `dpkg -s` reports the packages in FAKE_INSTALLED installed (NAME:config-files: removed, config kept),
`id -u` prints FAKE_UID, `sudo -n` works only when FAKE_SUDO=1, and `apt-get` records its
arguments instead of installing anything.  No network, no real apt.
"""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "tools" / "system-packages.sh"
NEEDED = ["libsuitesparse-dev", "libopenblas0-pthread", "build-essential"]

SHIMS = {
    "dpkg": 'for p in $FAKE_INSTALLED; do\n'
            '  [ "$p" = "$2" ] && { echo "Package: $2"; echo "Status: install ok installed"; exit 0; }\n'
            '  [ "$p" = "$2:config-files" ] && { echo "Package: $2"; echo "Status: deinstall ok config-files"; exit 0; }\n'
            'done\n'
            'echo "dpkg-query: package \'$2\' is not installed" >&2; exit 1\n',
    "id": 'echo "$FAKE_UID"\n',
    "apt-get": 'echo "$*" >> "$APT_LOG"\n',
    "sudo": '[ "$FAKE_SUDO" = 1 ] || { echo "sudo: a password is required" >&2; exit 1; }\n'
            '[ "$1" = -n ] && shift\n'
            'while case "$1" in *=*) true;; *) false;; esac; do export "$1"; shift; done\n'
            '"$@"\n',
}


def run(tmp_path: Path, *, installed=(), uid=0, sudo=False, shims=tuple(SHIMS), args=()):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    for name in shims:
        f = bin_dir / name
        f.write_text("#!/bin/sh\n" + SHIMS[name])
        f.chmod(0o755)
    log = tmp_path / "apt.log"
    env = {"PATH": str(bin_dir), "FAKE_INSTALLED": " ".join(installed), "FAKE_UID": str(uid),
           "FAKE_SUDO": "1" if sudo else "0", "APT_LOG": str(log), "PY": "python3-not-debian"}
    if "CHOLMOD_INCLUDE_DIRS" in os.environ:
        env["CHOLMOD_INCLUDE_DIRS"] = os.environ["CHOLMOD_INCLUDE_DIRS"]
    p = subprocess.run(["/bin/sh", str(SCRIPT), *args], env=env, capture_output=True, text=True, timeout=10)
    calls = log.read_text().splitlines() if log.exists() else []
    return p, calls


def installs(calls):
    return [c.split() for c in calls if c.split()[:1] == ["install"]]


def test_missing_as_root_installs_exactly_the_missing_packages_and_says_why(tmp_path):
    p, calls = run(tmp_path, installed=["build-essential"], uid=0)
    assert p.returncode == 0, p.stderr
    (cmd,) = installs(calls)
    assert [a for a in cmd if not a.startswith("-")] == ["install", "libsuitesparse-dev", "libopenblas0-pthread"]
    assert "-y" in cmd
    said = [line for line in p.stdout.splitlines() if line.startswith("modaldef: setup:")]
    assert len(said) == 1
    assert "libsuitesparse-dev (CHOLMOD headers for scikit-sparse)" in said[0]
    assert "libopenblas0-pthread (fast BLAS" in said[0] and said[0].endswith("with apt-get")
    assert "build-essential" not in said[0]


def test_missing_with_passwordless_sudo_installs_through_sudo(tmp_path):
    # build-essential removed with its config files kept: dpkg -s succeeds, but it is missing.
    p, calls = run(tmp_path, installed=["build-essential:config-files"], uid=1000, sudo=True)
    assert p.returncode == 0, p.stderr
    (cmd,) = installs(calls)
    assert [a for a in cmd if not a.startswith("-")] == ["install", *NEEDED]


def test_missing_without_root_or_sudo_stops_with_one_line_naming_the_command(tmp_path):
    for shims in (tuple(SHIMS), ("dpkg", "id", "apt-get")):  # sudo asks a password / no sudo at all
        p, calls = run(tmp_path, installed=["build-essential"], uid=1000, sudo=False, shims=shims)
        assert p.returncode != 0
        assert calls == []
        lines = (p.stdout + p.stderr).strip().splitlines()
        assert lines == ["modaldef: setup: run 'sudo apt-get install libsuitesparse-dev libopenblas0-pthread' first"]
        (tmp_path / "bin" / "sudo").unlink(missing_ok=True)


def test_nothing_missing_calls_no_apt_get_and_says_nothing(tmp_path):
    p, calls = run(tmp_path, installed=NEEDED, uid=1000, sudo=False)
    assert p.returncode == 0, p.stderr
    assert calls == []
    assert p.stdout == "" and p.stderr == ""


def test_extra_packages_from_ci_join_the_same_install(tmp_path):
    p, calls = run(tmp_path, installed=NEEDED, uid=0, args=["calculix-ccx=the peer FEM code", "chromium=a browser"])
    assert p.returncode == 0, p.stderr
    (cmd,) = installs(calls)
    assert [a for a in cmd if not a.startswith("-")] == ["install", "calculix-ccx", "chromium"]
    assert "calculix-ccx (the peer FEM code) and chromium (a browser)" in p.stdout


def test_not_debian_without_cholmod_headers_stops_with_one_line(tmp_path, monkeypatch):
    monkeypatch.setenv("CHOLMOD_INCLUDE_DIRS", str(tmp_path / "include"))
    p, calls = run(tmp_path, shims=("id",))
    assert p.returncode != 0 and calls == []
    (line,) = (p.stdout + p.stderr).strip().splitlines()
    assert line.startswith("modaldef: setup: CHOLMOD headers (cholmod.h) not found; run '")
    (tmp_path / "include" / "suitesparse").mkdir(parents=True)
    (tmp_path / "include" / "suitesparse" / "cholmod.h").write_text("")
    p, calls = run(tmp_path, shims=("id",))
    assert p.returncode == 0 and p.stdout == p.stderr == ""


def test_makefile_calls_the_preflight_before_pip():
    recipe = (SCRIPT.parents[1] / "Makefile").read_text()
    assert recipe.index("tools/system-packages.sh") < recipe.index("pip install")


def test_a_package_named_with_its_command_is_skipped_when_the_command_is_on_path(tmp_path):
    # NodeSource's nodejs ships node and npm; Debian's npm package conflicts with it, so the CI
    # asks for "npm/npm": installed only when no npm command exists.
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "npm").write_text("#!/bin/sh\n")
    (bin_dir / "npm").chmod(0o755)
    p, calls = run(tmp_path, installed=NEEDED, uid=0, args=["npm/npm=JavaScript tools", "nodejs/node=runs JS"])
    assert p.returncode == 0, p.stderr
    (cmd,) = installs(calls)
    assert [a for a in cmd if not a.startswith("-")] == ["install", "nodejs"]
    assert "nodejs (runs JS)" in p.stdout and "npm" not in p.stdout
