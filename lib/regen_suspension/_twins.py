"""Compiled twins of the plain-Python scalar physics.

Each function listed in :data:`PHYSICS` is compiled by numba *from its own
source*: the function object is rebuilt around the same code with a globals
table in which the physics helpers it calls are their compiled twins. The
plain-Python originals stay untouched and are what
:func:`regen_suspension.model.make_rhs` hands to ``solve_ivp``, so the fast
integrator and the reference integrator run identical equations.
"""
from __future__ import annotations

import types

import numba

from . import circuit, dampers, model

# in dependency order: a function may call only those listed before it
PHYSICS = (
    (dampers, ("piecewise_force", "_tanh", "_tanh_over_x", "saturating_force", "saturating_secant", "target_force", "target_secant", "target_branch")),
    (circuit, ("_sign", "passive_force", "fixed_setting", "controller_setting", "loop_resistance", "quasi_static_current", "fixed_damper_force", "current_rate", "damper_force")),
    (model, ("circuit_branch", "wheel_terms", "evaluate_body", "wheel_rate")),
)


#: numba's ``_nrt=False``: no reference counting of the arrays a function is passed. None of the physics allocates
#: or returns an array; each takes the parameter row ``p`` and is called four times a step (mostly not inlined), and
#: numba's refcount pruning leaves an atomic incref/decref pair of ``p`` on each branch of each (numba issues
#: 2345, 2350). With them the quarter car's conventional road case took 430 ns a step, without them 166-185 (one
#: thread, the same results to the bit); and two threads integrating slices of one packed parameter array contended
#: for the one counter.
NO_REFCOUNT = {"_nrt": False}


def _twin(module, name: str, compiled: dict, **options):
    """``module.name`` compiled from its own source, the physics it calls being the twins in ``compiled``."""
    fn = getattr(module, name)
    ns = dict(module.__dict__)
    ns.update(compiled)
    twin = types.FunctionType(fn.__code__, ns, fn.__name__, fn.__defaults__, fn.__closure__)
    twin.__module__ = module.__name__
    twin.__qualname__ = fn.__qualname__
    twin.__doc__ = fn.__doc__
    return numba.njit(cache=True, error_model="numpy", **NO_REFCOUNT, **options)(twin)


def _compile_all() -> dict:
    compiled: dict = {}
    for module, names in PHYSICS:
        for name in names:
            compiled[name] = _twin(module, name, compiled)
    return compiled


JIT = _compile_all()

#: ``wheel_terms`` once more, inlined where it is called (numba's ``inline="always"``): what the four stages of
#: the quarter car's unrolled plain step and of its RK4 piece (``piece_1_1``, every refinement's piece) call
#: (:mod:`regen_suspension.unrolled`).
#:
#: * The plain step: on the fixed-Re library grid the integration took 0.48-0.50 s against 0.53-0.56 s (three
#:   alternating runs), the same results to the bit, for about 1 s more of cold compile. In the full car's kernel
#:   it gained less (a road case 0.097-0.106 s against 0.105-0.113 s) for 4 s more of compile at every edit of the
#:   physics, so the half and full car keep the call. Inlining its callees too (``damper_force``) made the
#:   library's integration slower (0.61 s against 0.49 s).
#: * The piece: the library grid's loop went from 3.20 to 2.97 times the time of its reduction (``feed``, which it
#:   does not touch; medians of four alternating one-thread runs), and one of its cases (40 km/h, 194 ohm, its
#:   located switches 44 % of its time) from 177 to 145 ns a step (medians of four alternating runs). It costs no
#:   cold compile, because the loop's kinked step now calls the piece instead of holding four pieces' sixteen
#:   calls of its own: the three shapes compile in 42.0-46.3 s against 45.9-52.8 s, the full car in 12.9-18.2 s
#:   against 17.9-23.7 s (three alternating runs in fresh compiled folders).
JIT_INLINE = {"wheel_terms": _twin(model, "wheel_terms", JIT, inline="always")}
