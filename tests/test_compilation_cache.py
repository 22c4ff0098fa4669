"""JAX's persistent compilation cache: where it goes, how it is turned off, and that a
program read back from it gives the numbers a fresh compile gives."""

import os
import subprocess
import sys
from pathlib import Path

from biris import _compilation_cache as cc

PROGRAM = (
    "import biris, jax, jax.numpy as jnp\n"
    "x = jnp.linspace(0.0, 1.0, 4096).reshape(64, 64)\n"
    "print(repr(float(jax.jit(lambda a: jnp.tanh(a @ a.T).sum())(x))))\n"
)


def test_the_folder_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv("BIRIS_COMPILATION_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cc.cache_dir() == tmp_path / "biris" / "jax"
    monkeypatch.setenv("BIRIS_COMPILATION_CACHE", str(tmp_path / "mine"))
    assert cc.cache_dir() == tmp_path / "mine"
    for off in ("0", "off", "OFF"):
        monkeypatch.setenv("BIRIS_COMPILATION_CACHE", off)
        assert cc.cache_dir() is None


def _run(env) -> str:
    out = subprocess.run(
        [sys.executable, "-c", PROGRAM], env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip()


def test_a_cached_program_gives_the_numbers_of_a_fresh_compile(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"  # cache even this small one
    fresh = _run({**env, "BIRIS_COMPILATION_CACHE": "0"})
    folder = tmp_path / "cache"
    cold = _run({**env, "BIRIS_COMPILATION_CACHE": str(folder)})
    assert folder.is_dir() and any(folder.iterdir())  # the compile was written
    warm = _run({**env, "BIRIS_COMPILATION_CACHE": str(folder)})
    assert fresh == cold == warm


def test_a_folder_the_user_chose_is_kept(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}
    env |= {"JAX_COMPILATION_CACHE_DIR": str(tmp_path / "theirs")}
    env |= {"BIRIS_COMPILATION_CACHE": str(tmp_path / "ours")}
    code = "import biris, os; print(os.environ['JAX_COMPILATION_CACHE_DIR'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert Path(out.stdout.strip()) == tmp_path / "theirs"
