"""Compiled reconstruction kernels (numba), used by :mod:`backend.geometry` once loaded.

Every mirrored point is an affine combination of two per-sample terms (docs/geometry.md):

    out[i, j] = K[j] + m·A[j] + q·B[j],   m = L·cos β − |OH|,  q = L·sin β

with A[j] one value per slice (it depends on the tilt α), B[j] and K[j] constants of the rig
and pose.  Written with NumPy ufuncs that is ≥ 8 passes over memory — two transcendentals,
the products, and one strided pass per output column — so on a 2-core VM it costs 12–25 ns a
point (docs/performance.md).  Here it is one pass: each sample is read once and its three
coordinates written once, and the loop vectorises (AVX2/AVX-512 where the CPU has them)
because sin β and cos β are polynomials, not library calls:

* |β| ≤ 1 rad (the mirror spans ±25° of β): Taylor series of degree 11 (sin) and 12 (cos),
  evaluated in float64 — truncation error ≤ 1.6e-10, far below float32's 6e-8, so the result
  is the float64 formula rounded once to float32 (more accurate than the float32 ufunc form;
  tests/test_reconstruct_kernel.py pins both);
* any larger |β| takes the libm path (math.sin / math.cos per sample, still one pass).

numba's import and compilation cost about a second, which must not land on the terminal's
start-up or on a slice's latency: :func:`kernels` starts loading them on a background thread
the first time it is asked and returns None until they are ready (the caller then runs its
NumPy form); compiled code is cached on disk (``cache=True``), so later processes only load
it.  ``MIRRORSCAN_NO_NUMBA=1`` disables the compiled path, and a machine without numba simply
keeps the NumPy form.  :func:`load` waits for the kernels (benches, tests, the gateway).
"""

from __future__ import annotations

import os
import threading
from types import SimpleNamespace
from typing import Any

MAX_POLY_BETA = 1.0
"""Largest |β| (radians) for which sin and cos are the polynomials (cos β ≥ 0.54 there)."""

_lock = threading.Lock()
_state: dict[str, Any] = {"kernels": None, "thread": None, "error": None}


def _after_fork_in_child() -> None:
    """A forked child has no loader thread: let it load (or reuse what was loaded) afresh."""
    global _lock
    _lock = threading.Lock()
    if _state["kernels"] is None:
        _state["thread"] = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


def kernels():
    """The compiled kernels if they are ready, else None (and loading starts in the background)."""
    k = _state["kernels"]
    if k is not None or _state["error"] is not None:
        return k
    with _lock:
        if _state["thread"] is None and _state["kernels"] is None and _state["error"] is None:
            thread = threading.Thread(target=_load_quietly, name="numba-kernels", daemon=True)
            _state["thread"] = thread
            thread.start()
    return _state["kernels"]


def load(timeout: float | None = None):
    """Wait for the compiled kernels; None when numba is unavailable or disabled."""
    kernels()
    thread = _state["thread"]
    if thread is not None:
        thread.join(timeout)
    return _state["kernels"]


def unavailable_reason() -> str | None:
    """Why the compiled path is off (None while loading or once loaded)."""
    return _state["error"]


def _load_quietly() -> None:
    # Started from whichever thread reconstructs first — in the backend process that can be a
    # real-time (SCHED_FIFO) link thread, whose policy a new thread inherits: a second of
    # compiling must not run at real-time priority, so this thread drops to the normal one.
    if hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))  # 0: this thread (Linux)
        except OSError:
            pass
    try:
        if os.environ.get("MIRRORSCAN_NO_NUMBA"):
            raise RuntimeError("disabled by MIRRORSCAN_NO_NUMBA")
        _state["kernels"] = _compile()
    except Exception as exc:  # no numba, or it cannot compile here: the NumPy form stays
        _state["error"] = f"{type(exc).__name__}: {exc}"


def _compile() -> SimpleNamespace:
    import numpy as np

    from . import _numba_kernels as nk  # imports numba; the functions are compiled or loaded here

    # Compile (or load from the cache) the signatures used, on this thread.
    f32 = np.zeros(2, np.float32)
    nk.mirrored(
        np.zeros(1), f32, f32, 0.05, np.eye(3), np.zeros(3), 2, np.empty((2, 3), np.float32)
    )
    nk.odom_slice(0.1, 0.0, 0.0, 0.0, np.eye(3), np.zeros(3), 0.05, f32, f32)
    nk.odom_batch(
        np.zeros(1),
        np.array([0, 2]),
        f32,
        f32,
        np.zeros((1, 3)),
        np.eye(3)[None],
        np.zeros((1, 3)),
        np.full(1, 0.05),
        np.empty((2, 3), np.float32),
    )
    return SimpleNamespace(mirrored=nk.mirrored, odom_slice=nk.odom_slice, odom_batch=nk.odom_batch)
