# Extra config file for both runs of tests/slurm/run.sh (given after config/test.yaml).
# With a time budget, training anneals its learning rate by wall-clock time
# (kaguyadem/learn/train.py, learning_rate), so a Slurm run and a local run train different weights
# and every output downstream of `train` differs. Without a budget the schedule is step-based
# and the two runs must agree bit for bit.
train:
  unet: {time_budget_min: null}
  unet_tablecond: {time_budget_min: null}
