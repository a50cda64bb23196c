"""The compiled-kernel cache is keyed by the kernel sources, so it is never stale."""

from __future__ import annotations

import shutil
from pathlib import Path

from swarm_ctl.control import jit

PACKAGE = jit.PACKAGE_ROOT


def _copy_kernels(dest: Path) -> Path:
    for package in jit.KERNEL_PACKAGES:
        shutil.copytree(
            PACKAGE / package, dest / package, ignore=shutil.ignore_patterns("__pycache__")
        )
    return dest


def test_cache_dir_changes_with_any_kernel_source(tmp_path: Path) -> None:
    root = _copy_kernels(tmp_path / "pkg")
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    first = jit.cache_dir(root, env)
    assert first.parent == tmp_path / "cache" and first.is_dir()
    assert jit.cache_dir(root, env) == first  # same sources, same place
    # a change to a kernel that other kernels call (numba's own cache would miss it)
    fields = root / "control" / "fields.py"
    fields.write_text(fields.read_text() + "\n# changed\n")
    assert jit.cache_dir(root, env) != first


def test_cache_dir_defaults_to_the_user_cache(tmp_path: Path) -> None:
    got = jit.cache_dir(PACKAGE, {"XDG_CACHE_HOME": str(tmp_path)})
    assert got.parent == tmp_path / "swarm-ctl" / "numba"


def test_unusable_cache_falls_back_to_temp(tmp_path: Path) -> None:
    blocked = tmp_path / "not-a-directory"
    blocked.write_text("")  # mkdir under a file fails, even for root
    got = jit.cache_dir(PACKAGE, {"NUMBA_CACHE_DIR": str(blocked)})
    assert "swarm-ctl-numba" in got.parts and got.is_dir()


def test_the_live_cache_is_the_one_numba_uses() -> None:
    import numba

    assert str(jit.cache_dir()) == numba.config.CACHE_DIR
