"""The studies of notebook ``07_vehicle_models``: a full car against four quarter cars, the left/right
coherence, the laws' comfort at the seat, and the mass effect. Each returns a DataFrame.

:class:`VehicleStudy` holds what every study shares: the generator's flux density (every vehicle's
generator is the thesis's at that B, sized for the vehicle, :func:`~regen_suspension.vehicles.sized_circuit`),
the fixed resistor where a fixed-Re damper appears, the seat position, and the length and recording
of each random-road run. Each study takes ``cache=True`` to keep its table in ``runs/.cache`` (keyed by
the package's source and every input, :func:`regen_suspension.sweeps.kept`), as the sweeps do.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from . import vehicles as VH
from .parameters import ParameterError, check_positive, thesis_generator
from .simulation import prepare_case, run_all, run_many, simulate

#: steps from four uncoupled quarter cars to the preset (:meth:`VehicleStudy.full_vs_quarter`)
LADDER = ("1 rear road (uncoupled corners)", "2 + weight split", "3 + pitch coupling",
          "4 + right track and roll (preset)")
COHERENCES = ("identical", "ammon", "isotropic", "independent")


@dataclass(frozen=True)
class VehicleStudy:
    """Settings shared by the vehicle studies.

    Parameters
    ----------
    flux_density_t : float
        B of every vehicle's generator, T (the thesis's 1.37 by default).
    re_ohm : float
        The external resistance of a fixed-Re damper, ohm.
    seat_fraction : float
        The seat along the wheelbase: 0 over the rear axle, 1 over the front.
    run_s : float
        Each random-road run, s (the metrics skip a 2 s settling allowance inside it).
    record_dt_s : float
        Recording interval, s.
    """

    flux_density_t: float = 1.37
    re_ohm: float = 40.0
    seat_fraction: float = 0.6
    run_s: float = 30.0
    record_dt_s: float = 1e-3

    def __post_init__(self):
        check_positive("flux_density_t", self.flux_density_t, "generator flux density B, T")
        check_positive("re_ohm", self.re_ohm, "external resistance, ohm", allow_zero=True)
        check_positive("run_s", self.run_s, "length of each run, s")
        VH.vehicle_preset("thesis_car").with_seat_at(self.seat_fraction)  # checked, named

    # ------------------------------------------------------------ set-up

    def _kept(self, kind: str, inputs: tuple, compute):
        """``compute()``, kept as ``<cache_dir>/vehicle-<kind>-<key>.pkl``, the key of this study and ``inputs``."""
        from .sweeps import kept  # sweeps imports the vehicle models, not these studies: no cycle

        return kept(f"vehicle-{kind}", (self, *inputs), compute)

    def preset(self, name: str, kind: str = "full") -> VH.VehicleModel:
        """The preset with this study's seat."""
        return VH.vehicle_preset(name, kind).with_seat_at(self.seat_fraction)

    def circuit(self, model, sizing: str = "units"):
        """``(generator, circuit, units)`` of each wheel: the thesis's generator at B, sized for the vehicle."""
        return VH.sized_circuit(model, thesis_generator(flux_density_t=self.flux_density_t), sizing=sizing)

    def damper(self, model, name: str):
        """The workbook's damper ``name``, scaled to the vehicle (:func:`~regen_suspension.vehicles.vehicle_damper`)."""
        return VH.vehicle_damper(model, name, re_ohm=self.re_ohm if name == "fixed_re" else None)

    def case(self, model, road, law: str, speed_kmh: float, sizing: str = "units", **kw):
        """A prepared vehicle case of ``model`` with damper ``law`` on ``road``: ``run_s`` long."""
        g, c, _ = self.circuit(model, sizing)
        return prepare_case(road, self.damper(model, law), speed_kmh, self.run_s, vehicle=model, generator=g, circuit=c,
                            record_dt_s=self.record_dt_s, **kw)

    def quarter_case(self, preset: str, road, law: str, speed_kmh: float):
        """The preset's quarter car (:func:`~regen_suspension.vehicles.preset_quarter`) with the same law and generator."""
        qv = VH.preset_quarter(preset)
        g, c, _ = self.circuit(qv)
        return prepare_case(road, self.damper(qv, law), speed_kmh, self.run_s, vehicle=qv, generator=g, circuit=c,
                            record_dt_s=self.record_dt_s)

    # ------------------------------------------------------------ studies

    def headline(self, vehicle: str, damper: str, speed_kmh: float, roads: dict) -> dict:
        """The full car's seat comfort, road load and harvest on each road: ``<road>_<metric>`` keys."""
        car = self.preset(vehicle)
        out = {}
        for rname, run in zip(roads, run_all([self.case(car, road, damper, speed_kmh) for road in roads.values()])):
            m = run.metrics()
            out |= {f"{rname}_rms_acc_mps2": m["seat_rms_acc_mps2"], f"{rname}_seat_wk_rms_mps2": m["seat_wk_rms_mps2"],
                    f"{rname}_seat_vtv_mps2": m["seat_vtv_mps2"], f"{rname}_max_dlc": m["max_dlc"],
                    f"{rname}_total_energy_wh_per_km": m.get("total_energy_wh_per_km", 0.0),
                    f"{rname}_rms_pitch_acc_radps2": m["rms_pitch_acc_radps2"],
                    f"{rname}_rms_roll_acc_radps2": m["rms_roll_acc_radps2"]}
        return out

    @staticmethod
    def ladder(base: VH.VehicleModel) -> list:
        """``(label, model, coherence)`` of the four :data:`LADDER` steps from four uncoupled quarter cars to ``base``."""
        m0 = replace(base, a_m=0.5 * base.wheelbase_m, b_m=0.5 * base.wheelbase_m)
        m0 = replace(m0, pitch_inertia_kgm2=m0.body_mass_kg * m0.a_m * m0.b_m)
        m1 = replace(base, pitch_inertia_kgm2=base.body_mass_kg * base.a_m * base.b_m)
        return [(LADDER[0], m0, "identical"), (LADDER[1], m1, "identical"), (LADDER[2], base, "identical"),
                (LADDER[3], base, "isotropic")]

    def full_vs_quarter(self, vehicle: str, roads: dict, laws, speed_kmh: float, cache: bool = False) -> pd.DataFrame:
        """The full car's harvest against four times its quarter car's, one cause switched on per step.

        Indexed by (road, damper, step); ``full_over_four_quarter`` is the ratio of the harvests.
        """
        if cache:
            return self._kept("full-vs-quarter", (vehicle, roads, tuple(laws), speed_kmh),
                              lambda: self.full_vs_quarter(vehicle, roads, laws, speed_kmh))
        car = self.preset(vehicle)
        cases, keys = [], []
        for rname, road in roads.items():
            for law in laws:
                for label, m, coh in self.ladder(car):
                    cases.append(self.case(m, road, law, speed_kmh, coherence=coh))
                    keys.append((rname, law, label))
        runs = run_all(cases)
        qv = VH.preset_quarter(vehicle)
        quarter = {}
        for rname, road in roads.items():
            for law in laws:
                g, c, _ = self.circuit(qv)
                quarter[(rname, law)] = simulate(road, self.damper(qv, law), speed_kmh, self.run_s, vehicle=qv,
                                                 generator=g, circuit=c, record_dt_s=self.record_dt_s).metrics()
        rows = []
        for (rname, law, label), run in zip(keys, runs):
            m = run.metrics()
            q = quarter[(rname, law)]
            four = 4 * q.get("energy_wh_per_km", 0.0)
            full = m.get("total_energy_wh_per_km", 0.0)
            rows.append({"road": rname, "damper": law, "step": label, "full_car_wh_per_km": full,
                         "four_quarter_wh_per_km": four, "full_over_four_quarter": full / four if four else float("nan"),
                         "full_mean_pod_w": m["total_mean_pod_w"], "four_quarter_mean_pod_w": 4 * q["mean_pod_w"],
                         "seat_wk_rms_mps2": m["seat_wk_rms_mps2"], "quarter_wk_rms_mps2": q["wk_rms_acc_mps2"],
                         "rms_pitch_acc_radps2": m["rms_pitch_acc_radps2"], "rms_roll_acc_radps2": m["rms_roll_acc_radps2"]})
        return pd.DataFrame(rows).set_index(["road", "damper", "step"])

    def coherence_models(self, vehicle: str, roads: dict, damper: str, speed_kmh: float,
                         coherences=COHERENCES, cache: bool = False) -> pd.DataFrame:
        """The full car on left/right tracks of each coherence model, indexed by (road, coherence)."""
        if cache:
            return self._kept("coherence", (vehicle, roads, damper, speed_kmh, tuple(coherences)),
                              lambda: self.coherence_models(vehicle, roads, damper, speed_kmh, coherences))
        car = self.preset(vehicle)
        cases, keys = [], []
        for rname, road in roads.items():
            for coh in coherences:
                cases.append(self.case(car, road, damper, speed_kmh, coherence=coh))
                keys.append((rname, coh))
        rows = []
        for (rname, coh), run in zip(keys, run_all(cases)):
            m = run.metrics()
            rows.append({"road": rname, "coherence": coh, "total_wh_per_km": m.get("total_energy_wh_per_km", 0.0),
                         "total_mean_pod_w": m["total_mean_pod_w"], "rms_roll_acc_radps2": m["rms_roll_acc_radps2"],
                         "seat_wk_rms_mps2": m["seat_wk_rms_mps2"], "seat_wd_y_rms_mps2": m["seat_wd_y_rms_mps2"]})
        return pd.DataFrame(rows).set_index(["road", "coherence"])

    def comfort_laws(self, vehicle: str, roads: dict, speeds, laws, cache: bool = False) -> tuple[pd.DataFrame, pd.DataFrame]:
        """Seat comfort of the full car and the quarter car's Wk for each law: ``(absolute, relative)``.

        Both indexed by (road, speed_kmh, damper); the relative table holds each law's change against
        the conventional damper (which ``laws`` must include): ``quarter_wk_change``,
        ``seat_wk_change``, ``seat_vtv_change``.
        """
        if "conventional" not in laws:
            raise ParameterError(f"laws = {tuple(laws)!r}: must include 'conventional', the reference")
        if cache:
            return self._kept("comfort", (vehicle, roads, tuple(speeds), tuple(laws)),
                              lambda: self.comfort_laws(vehicle, roads, speeds, laws))
        car = self.preset(vehicle)
        cases, keys, qcases = [], [], []
        for rname, road in roads.items():
            for s in speeds:
                for law in laws:
                    cases.append(self.case(car, road, law, s))
                    keys.append((rname, s, law))
                    qcases.append(self.quarter_case(vehicle, road, law, s))
        full = [r.metrics() for r in run_all(cases)]
        qm = run_many(qcases, lambda run: run.metrics())
        rows = []
        for i, (rname, s, law) in enumerate(keys):
            rows.append({"road": rname, "speed_kmh": s, "damper": law, "seat_wk_rms_mps2": full[i]["seat_wk_rms_mps2"],
                         "seat_vtv_mps2": full[i]["seat_vtv_mps2"], "seat_wd_x_rms_mps2": full[i]["seat_wd_x_rms_mps2"],
                         "seat_wd_y_rms_mps2": full[i]["seat_wd_y_rms_mps2"],
                         "quarter_wk_rms_mps2": qm.iloc[i]["wk_rms_acc_mps2"]})
        comfort = pd.DataFrame(rows).set_index(["road", "speed_kmh", "damper"])
        base = comfort.xs("conventional", level="damper")
        rel = []
        for (rname, s, law), r in comfort.iterrows():
            if law == "conventional":
                continue
            b = base.loc[(rname, s)]
            rel.append({"road": rname, "speed_kmh": s, "damper": law,
                        "quarter_wk_change": r.quarter_wk_rms_mps2 / b.quarter_wk_rms_mps2 - 1,
                        "seat_wk_change": r.seat_wk_rms_mps2 / b.seat_wk_rms_mps2 - 1,
                        "seat_vtv_change": r.seat_vtv_mps2 / b.seat_vtv_mps2 - 1})
        return comfort, pd.DataFrame(rel).set_index(["road", "speed_kmh", "damper"])

    def mass_effect(self, vehicles, roads: dict, speeds, laws=("conventional", "continuous_symmetric"),
                    cache: bool = False) -> pd.DataFrame:
        """Harvest per damper and per tonne, efficiency and comfort of each vehicle.

        ``vehicles``: ``(label, preset, sizing)`` triples. Indexed by (vehicle, road, speed_kmh, damper).
        """
        if cache:
            return self._kept("mass-effect", (tuple(vehicles), roads, tuple(speeds), tuple(laws)),
                              lambda: self.mass_effect(vehicles, roads, speeds, laws))
        cases, keys = [], []
        for label, name, sizing in vehicles:
            m = self.preset(name)
            for rname, road in roads.items():
                for s in speeds:
                    for law in laws:
                        cases.append(self.case(m, road, law, s, sizing))
                        keys.append((label, rname, s, law))
        rows = []
        for (label, rname, s, law), run in zip(keys, run_all(cases)):
            m = run.metrics()
            w = run.model.wheels
            rows.append({"vehicle": label, "road": rname, "speed_kmh": s, "damper": law,
                         "total_mass_t": run.model.total_mass_kg / 1000.0,
                         "wh_per_km_per_damper": m.get("energy_wh_per_km_per_damper", float("nan")),
                         "wh_per_km_per_tonne": m.get("energy_wh_per_km_per_tonne", float("nan")),
                         "mean_pob_w_per_damper": np.mean([m.get(f"mean_pob_w_{x}", float("nan")) for x in w]),
                         "mean_pod_w_per_damper": m["total_mean_pod_w"] / len(w),
                         "efficiency_rms": np.mean([m.get(f"efficiency_rms_{x}", float("nan")) for x in w]),
                         "seat_wk_rms_mps2": m["seat_wk_rms_mps2"], "seat_vtv_mps2": m["seat_vtv_mps2"],
                         "max_dlc": m["max_dlc"]})
        return pd.DataFrame(rows).set_index(["vehicle", "road", "speed_kmh", "damper"])
