# Chapter 4 over speed x road factor x damper: the regeneration efficiency curves of
# 04_energy_regeneration, one kernel per case, only up to the notebook's headline cell.
#   python -m regen_suspension.workflow.papermill_sweep notebooks/sweeps/ch4_efficiency.yaml   (or: make sweep SPEC=...)
# results.csv columns city_efficiency_rms and offroad_efficiency_rms over speed_kmh give the peaks the
# notebook's Figs. 4.5 and 4.10 show (road_factor 1.0); 1.5 is a rougher variant of both roads.
notebook: 04_energy_regeneration
output: runs/sweeps/ch4_efficiency
cells: headline
parameters:
  speed_kmh: [10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
  road_factor: [1.0, 1.5]
  damper: [continuous_asymmetric, continuous_symmetric]
