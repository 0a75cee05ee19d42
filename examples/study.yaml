# A report study: `workbench report --params examples/study.yaml --out reports/battery-study`
# `parameters` apply to every run; `grid` expands into one run per combination (here 2 x 2 = 4
# runs of notebook 04). `workbench report --help` lists every notebook's parameters.
parameters:
  STEP_S: 0.5
  SOC_MIN: 0.55
  SOC_MAX: 0.65
grid:
  CYCLE: [NEDC, WLTC_3b]
  BATTERY_FACTOR: [1.0, 2.0]
