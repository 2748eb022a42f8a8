"""Offscreen OpenGL backend selection for MuJoCo (EGL, then OSMesa); scripts call it first.

MuJoCo (and dm_control) fix their GL backend when first imported, from the `MUJOCO_GL`
environment variable, and `import flock_mj` imports MuJoCo with `MUJOCO_GL=egl` unless it is set.
A script that renders therefore starts with::

    from flock_mj.viz.gl import select_backend
    select_backend()          # before anything renders

`select_backend` honours a `MUJOCO_GL` the user set; otherwise it probes EGL, then OSMesa, each in
a subprocess (a probe that crashes cannot take the caller down). If the backend it picks is not the
one this process has already loaded, it re-executes the script with `MUJOCO_GL` set (the only way
to switch: PyOpenGL fixes its platform once per process). This module imports neither MuJoCo nor
any other part of flock_mj, so that it stays cheap and safe to import.
"""

from __future__ import annotations

import os
import subprocess
import sys

BACKENDS = ("egl", "osmesa")
"""Offscreen backends tried in this order when MUJOCO_GL is not set."""

INSTALL_HINTS = {
    "egl": "EGL: install libegl1 and a Mesa EGL driver (Debian/Ubuntu: apt-get install libegl1 "
           "libegl-mesa0), or an NVIDIA driver with EGL",
    "osmesa": "OSMesa: apt-get install libosmesa6",
}
"""What to install for each backend; quoted in `RenderBackendError` messages."""

DEFAULT_BACKEND = "egl"
"""What flock_mj/__init__.py puts in MUJOCO_GL when it is unset."""

_PROBE = """
import mujoco
model = mujoco.MjModel.from_xml_string(
    '<mujoco><worldbody><light pos="0 0 2"/><geom type="sphere" size="0.2"/>'
    '<camera name="c" pos="0 0 2"/></worldbody></mujoco>')
data = mujoco.MjData(model)
mujoco.mj_forward(model, data)
renderer = mujoco.Renderer(model, 16, 16)
try:
    renderer.update_scene(data, camera="c")
    image = renderer.render()
    assert image.shape == (16, 16, 3) and image.any(), "blank probe frame"
finally:
    renderer.close()
"""


class RenderBackendError(RuntimeError):
    """No usable offscreen OpenGL backend; the message says what to install."""


def backend_error_message(failures: dict[str, str]) -> str:
    """The message of a `RenderBackendError` for backends that failed with the given reasons."""
    lines = ["no usable offscreen OpenGL backend for MuJoCo rendering:"]
    lines += [f"  MUJOCO_GL={name} failed: {why}" for name, why in failures.items()]
    lines.append("Install one of:")
    lines += [f"  {INSTALL_HINTS.get(name, name)}" for name in failures]
    lines.append("then set MUJOCO_GL=egl or MUJOCO_GL=osmesa (or leave it unset to auto-select).")
    return "\n".join(lines)


def probe_backend(name: str, timeout: float = 60.0) -> str | None:
    """Renders one tiny frame with `MUJOCO_GL=name` in a fresh Python process.

    Returns:
        None if it worked, otherwise a one-line reason (the last line of the child's error).
    """
    env = dict(os.environ, MUJOCO_GL=name)
    env.pop("PYOPENGL_PLATFORM", None)  # mujoco.egl / mujoco.osmesa set it for their own platform
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                              text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return f"probe timed out after {timeout:.0f} s"
    if proc.returncode == 0:
        return None
    tail = [line for line in proc.stderr.strip().splitlines() if line.strip()]
    return tail[-1] if tail else f"probe exited with status {proc.returncode}"


def choose_backend(requested: str | None = None) -> str:
    """The backend to use: `requested` if it works, else the first working one of `BACKENDS`.

    Args:
        requested: a MUJOCO_GL value the user asked for, or None to auto-select.

    Raises:
        RenderBackendError: the requested backend, or every candidate, fails its probe.
    """
    candidates = (requested.lower().strip(),) if requested else BACKENDS
    failures: dict[str, str] = {}
    for name in candidates:
        why = probe_backend(name)
        if why is None:
            return name
        failures[name] = why
    raise RenderBackendError(backend_error_message(failures))


def requested_backend() -> str | None:
    """The MUJOCO_GL the user set, or None if unset or only defaulted by `import flock_mj`.

    flock_mj's default ("egl") is told apart from a user's choice by the environment the process
    started with (/proc/self/environ on Linux).
    """
    value = os.environ.get("MUJOCO_GL")
    if value is None or value.lower().strip() != DEFAULT_BACKEND:
        return value
    return value if _in_initial_environment("MUJOCO_GL") else None


def _in_initial_environment(name: str) -> bool:
    try:
        with open("/proc/self/environ", "rb") as f:
            entries = f.read().split(b"\0")
    except OSError:
        return True  # cannot tell: treat it as the user's choice
    return any(entry.startswith(name.encode() + b"=") for entry in entries)


def select_backend(*, reexec: bool = True) -> str:
    """Picks the offscreen GL backend for this process; call it first in a rendering script.

    Args:
        reexec: if MuJoCo is already loaded with another backend, re-execute the script
            (`sys.orig_argv`) with MUJOCO_GL set to the choice; if False, raise instead.

    Returns:
        "egl" or "osmesa" (or whatever MUJOCO_GL asked for), now set in `os.environ`.

    Raises:
        RenderBackendError: no backend works (the message says what to install), or MuJoCo is
            loaded with another backend and `reexec` is False.
    """
    chosen = choose_backend(requested_backend())
    loaded = os.environ.get("MUJOCO_GL") if "mujoco" in sys.modules else None
    if loaded is None or loaded.lower().strip() == chosen:
        os.environ["MUJOCO_GL"] = chosen
        return chosen
    if not reexec:
        raise RenderBackendError(
            f"mujoco was imported with MUJOCO_GL={loaded}, but only {chosen} works here; "
            f"start the process with MUJOCO_GL={chosen}")
    env = dict(os.environ, MUJOCO_GL=chosen)
    env.pop("PYOPENGL_PLATFORM", None)
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, [sys.executable, *sys.orig_argv[1:]], env)
    raise AssertionError("unreachable")  # pragma: no cover
