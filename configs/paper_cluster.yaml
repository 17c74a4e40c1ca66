# The paper's scale on a Ray cluster (`ray start --head` + workers, or KubeRay):
#   duo run --preset paper --address auto
# This file only adds what differs from the preset; everything else comes from it.
name: paper-cluster
run_dir: /data/duo-runs
seed: 0
optimizer:
  device: auto        # CUDA for training and sampling when the head node has a GPU
dispatch:
  address: auto
  batch_size: 8
  max_in_flight: 2
  max_restarts: 5
  max_task_retries: 5
checkpoint:
  keep_last: 3
