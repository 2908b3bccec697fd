"""Compile every kernel once, before several processes would each compile it at the same time.

numba compiles a function the first time a process calls it and keeps the result in the keyed
folder (:mod:`regen_suspension.jit_cache`); the next process loads it in well under a second. But
processes that start together on an empty folder (``make test``'s two workers and the notebooks'
kernels they start, ``make run``'s two notebooks) each compile the same kernels: the quarter car's
alone takes about 15 s, and that work is done twice. :func:`warm` runs one small workload of every
compiled path in two processes at once (the quarter car in one, the half and full car in the other),
so that every later process loads what they wrote. With the folder already filled it costs the two
processes' start, about 2 s.

    python -m regen_suspension.workflow.warm            # both parts, in parallel
    python -m regen_suspension.workflow.warm quarter    # one part, in this process
"""
from __future__ import annotations

import os
import subprocess
import sys
import time

PARTS = ("quarter", "vehicles")


def _quarter() -> None:
    """The quarter car: every damper kind and policy, the coil's inductance, a sine, the generic kernel, metrics."""
    import regen_suspension as rs
    from regen_suspension import efficiency, simulation

    road = rs.city_road(length_m=100.0)
    dampers = [rs.conventional(), rs.regenerative(), rs.regenerative("continuous_symmetric"),
               rs.regenerative("discontinuous_asymmetric", "voltage_switched"),
               rs.regenerative("discontinuous_asymmetric", "as_printed"), rs.dampers.fixed_re(50.0)]
    for d in dampers:
        rs.simulate(road, d, 40.0).metrics()
    rs.simulate(road, rs.regenerative(), 40.0, generator=rs.thesis_generator(inductance=True)).metrics()
    rs.simulate(road, rs.regenerative(), 40.0, circuit=rs.converter_circuit()).metrics()
    rs.sine_sweep([2.0], 0.01, rs.regenerative("discontinuous_asymmetric", "voltage_switched"))
    case = simulation.prepare_case(road, rs.regenerative(), 40.0, None, None, None, None, None)
    list(simulation.run_cases([case], generic=True))
    efficiency.powers_at(0.1, rs.regenerative())


def _vehicles() -> None:
    """The half and the full car, with a damper whose force jumps at a switch (the located refinement)."""
    import regen_suspension as rs

    road = rs.city_road(length_m=100.0)
    for kind in ("half", "full"):
        car = rs.vehicle_preset("thesis_car", kind)
        gen, circ, _units = rs.vehicles.sized_circuit(car, sizing="units")
        for name, policy in (("continuous_symmetric", "feasible"), ("discontinuous_asymmetric", "voltage_switched")):
            rs.simulate(road, rs.vehicle_damper(car, name, policy), 40.0, vehicle=car, generator=gen,
                        circuit=circ).metrics()


def warm(parts=PARTS) -> float:
    """Run ``parts`` each in its own process, all at once; returns the seconds taken.

    Raises RuntimeError with a part's error output if it fails (a broken kernel is found here, not
    later in every process that would have compiled it).
    """
    t0 = time.perf_counter()
    procs = {p: subprocess.Popen([sys.executable, "-m", "regen_suspension.workflow.warm", p], stdout=subprocess.DEVNULL,
                                 stderr=subprocess.PIPE, text=True, env=dict(os.environ, MPLBACKEND="Agg"))
             for p in parts}
    failed = []
    for p, proc in procs.items():
        _out, err = proc.communicate()
        if proc.returncode != 0:
            failed.append(f"{p}: exit {proc.returncode}\n{err.strip()[-2000:]}")
    if failed:
        raise RuntimeError("compiling the kernels failed: " + "\n".join(failed))
    return time.perf_counter() - t0


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else list(argv)
    bad = [a for a in args if a not in PARTS]
    if bad:
        print(f"part(s) {bad} unknown: give any of {PARTS}, or none for all of them in parallel", file=sys.stderr)
        return 2
    if not args:
        print(f"kernels compiled or loaded in {warm():.1f} s")
        return 0
    for a in args:
        {"quarter": _quarter, "vehicles": _vehicles}[a]()
    return 0


if __name__ == "__main__":
    sys.exit(main())
