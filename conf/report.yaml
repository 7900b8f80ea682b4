# `wmcdt report`: reduce the /episode records of every log under the given paths.
defaults:
  - report_schema
  - _self_
runs_root: ${oc.env:WMCDT_RUNS_ROOT,runs}
out_dir: ${runs_root}/report
