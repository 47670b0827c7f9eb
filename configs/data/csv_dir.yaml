# A directory of recordings in cinfer's CSV format, one folder per true model:
#   <path>/<model>/*.csv   (experiments 1 and 2).  Options as data/csv.
kind: csv
path: ???
