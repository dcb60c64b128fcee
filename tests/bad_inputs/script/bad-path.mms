# a path file next to the script
WALK along bad-path.csv
