# A recording in cinfer's CSV format.
kind: csv
path: ???
wrench_frame: world
