# `wmcdt report`: reduce the /episode and /civ records of every log under the given paths.
defaults:
  - report_schema
  - _self_
runs_root: ${oc.env:WMCDT_RUNS_ROOT,runs}
out_dir: ${runs_root}/report
convergence_level: 1.0     # return per kbit whose first crossing is tabulated (paper Fig. conv: 1.0)
