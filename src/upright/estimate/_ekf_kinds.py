"""The EKF's kernels for one plant kind: copies of :mod:`upright.estimate._ekf`'s model
functions and step in which the kind is a constant, so a process compiles only the physics of
the robot it runs (the cart-pole's EKF does not compile the two-wheeler's); and the step's
parts compiled ahead, for a second process (:mod:`upright.app.ahead`)."""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import numba
import numpy as np

import upright._cache  # noqa: F401  (numba's stamps: before the kernels below)
from upright._codes import ROBOT_MODEL
from upright._specialise import specialised
from upright.estimate._ekf import (
    NZ,
    _deriv,
    ekf_step,
    linear_prm,
    model_F,
    model_f,
    model_H,
    model_h,
    model_impulse,
)
from upright.plants.integrate import KIND_NAMES, for_kind

__all__ = ["MADE", "Kernels", "compile_step_parts", "kernels", "kernels_for"]

MADE: dict[str, Any] = {}  # the copies kernels() compiled, by name


class Kernels(NamedTuple):
    """A model's five functions and the filter's step, compiled for one model kind."""

    f: Any
    F: Any
    h: Any
    H: Any
    impulse: Any
    step: Any


def kernels_for(prm: tuple[Any, ...]) -> Kernels:
    """The compiled functions of the model ``prm``: its plant kind's own copies."""
    return kernels(int(prm[1]) if prm[0] == ROBOT_MODEL else -1)


@functools.cache
def kernels(kind: int) -> Kernels:
    """The model functions and :func:`ekf_step` compiled for plant ``kind`` alone (−1: the
    linear model, or any kind chosen at run time): the hobby robot's EKF does not compile the
    cart-pole's physics, nor the seed's the wheeled robot's."""
    if kind < 0:
        made = Kernels(model_f, model_F, model_h, model_H, model_impulse, ekf_step)
    else:
        name = KIND_NAMES[kind]
        accel, jacobian = for_kind(kind)

        def copy(function: Any, **calls: Any) -> Any:
            made = numba.njit(cache=True)(specialised(
                function.py_func, f"{function.py_func.__name__}_{name}", KIND=kind, **calls))
            MADE[made.py_func.__name__] = made
            return made

        deriv = copy(_deriv, plant_accel=accel)
        f = copy(model_f)
        F = copy(model_F, plant_jacobian=jacobian)
        h = copy(model_h, _deriv=deriv)
        H = copy(model_H, _deriv=deriv, plant_jacobian=jacobian)
        impulse = copy(model_impulse, plant_accel=accel)
        made = Kernels(f, F, h, H, impulse, copy(ekf_step, model_f=f, model_F=F, model_h=h,
                                                  model_H=H, model_impulse=impulse))
    _load_for_python(made)
    return made


def compile_step_parts(arguments: tuple[Any, ...]) -> None:
    """Compile (and cache) every function :func:`ekf_step` calls but the model's five, for
    these arguments (:meth:`~upright.estimate.kalman.ExtendedKalmanFilter.step_arguments`),
    without running anything: a copy of the step whose model functions are stand-ins of the
    same types. A second process does this while the first compiles the model
    (:mod:`upright.app.ahead`); the step itself, compiled after, then finds its parts on
    disk."""
    stand_ins = {
        "model_f": numba.njit(lambda z, u, dt, prm: np.zeros(NZ)),
        "model_F": numba.njit(lambda z, u, dt, prm: np.zeros((NZ, NZ))),
        "model_h": numba.njit(lambda z, u, prm: np.zeros(NZ)),
        "model_H": numba.njit(lambda z, u, prm: np.zeros((NZ, NZ))),
        "model_impulse": numba.njit(lambda z, prm: np.zeros(NZ))}
    copy = numba.njit(specialised(ekf_step.py_func, "ekf_step_parts", **stand_ins))
    copy.compile(tuple(numba.typeof(a) for a in arguments))  # type: ignore[no-untyped-call]  # numba untyped


def _load_for_python(made: Kernels) -> None:
    """Dispatch the model's functions once from Python, before any compiled engine calls them:
    numba (0.68) keeps the environment a function needs to return an array to Python only when
    that function is first loaded from its cache by a Python call; loaded first as the callee
    of a compiled engine (a Monte Carlo, a run), a later Python call fails
    ("NRT_adapt_ndarray_to_python: 'descr' is NULL": building a Kalman filter after ``upright
    robust`` in the same process). One call each on a zero linear model: a few milliseconds
    from the cache."""
    z = np.zeros(6)
    prm = linear_prm(np.eye(6), np.zeros((6, 1)), np.zeros((1, 6)), np.zeros((1, 1)), np.zeros(1))
    made.f(z, 0.0, 0.005, prm)
    made.F(z, 0.0, 0.005, prm)
    made.h(z, 0.0, prm)
    made.H(z, 0.0, prm)
    made.impulse(z, prm)
