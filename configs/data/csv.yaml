# A recording in cinfer's CSV format.  Options and defaults: cinfer_jax.load_csv
# (data.wrench_frame, data.quat_order, data.units, data.time_offset).
kind: csv
path: ???
