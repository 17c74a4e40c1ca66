# Ray cluster launcher config: DUO on a set of machines you already have
# (Ray's "local" provider: no cloud, the launcher reaches each machine by SSH).
#
# Requirements on every machine: Linux, Python 3.11 (`python3.11`), SSH access
# for auth.ssh_user with the key below, the machines able to reach each other
# on Ray's ports (6379 and the ports Ray picks; simplest is an open private
# network between them).
#
#   cd <repository root>                           # file_mounts below sync "."
#   ray up deploy/ray-cluster.local.yaml           # install + start head and workers
#   ray attach deploy/ray-cluster.local.yaml       # shell on the head
#   ray down deploy/ray-cluster.local.yaml         # stop Ray on all machines
#
# docs/cluster.md walks through a run, the sizing arithmetic and resuming.
# Validated by tests/deploy/test_launcher_yaml.py against the schema of the
# installed ray and ray's own config preparation (`ray up` runs the same).
#
# The local provider has exactly one node type, which Ray fills in itself:
# this file must not name available_node_types / head_node_type. Each machine
# offers what `ray start --num-cpus` below tells Ray.

cluster_name: duo-octopus-local

provider:
  type: local
  # Replace with your machines' addresses (these are documentation addresses).
  head_ip: 192.0.2.10
  worker_ips:
    - 192.0.2.11
    - 192.0.2.12
    - 192.0.2.13

auth:
  ssh_user: duo
  ssh_private_key: ~/.ssh/id_ed25519

# How the machines get the package: the launcher rsyncs this checkout (the
# directory `ray up` is run from) to every machine, and the setup commands
# install it into a venv there. Ray, torch and the rest come from the pins in
# pyproject.toml, so every machine runs the same versions as the head.
# Ray token authentication (RAY_AUTH_MODE=token in the start commands below):
# the token file made on the launching machine by `ray get-auth-token --generate`
# is copied to every node, where Ray reads it from its default path.
file_mounts:
  "~/duo-cyberoctopus": "."
  "~/.ray/auth_token": "~/.ray/auth_token"
rsync_exclude:
  - ".venv"
  - "runs"
  - "**/__pycache__"
  - ".git"

setup_commands:
  # torch first, from PyTorch's CPU wheel index (a plain `pip install` of the
  # package would pull the multi-GB CUDA build of torch from PyPI).
  - >-
    test -x ~/duo-venv/bin/python || python3.11 -m venv ~/duo-venv;
    ~/duo-venv/bin/pip install --quiet torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu
  - ~/duo-venv/bin/pip install --quiet ~/duo-cyberoctopus
  # Commands below and `ray attach` shells then find `ray` and `duo` on PATH.
  - >-
    grep -qxF 'source ~/duo-venv/bin/activate' ~/.bashrc
    || echo 'source ~/duo-venv/bin/activate' >> ~/.bashrc

# The head runs the GCS and the coordinator (`duo run`, DUO's torch training);
# --num-cpus=0 keeps simulation actors off it, so training keeps its cores.
# (With few machines, give the head some CPUs instead: the coordinator trains
# only between iterations, while simulations run.)
# Note: the launcher runs every command, `ray exec` ones too, with
# OMP_NUM_THREADS=1; start `duo run` with OMP_NUM_THREADS=<head's cores> so
# that DUO's torch training uses the head (docs/cluster.md has the line).
head_start_ray_commands:
  - ray stop
  - >-
    ulimit -n 65536;
    RAY_AUTH_MODE=token ray start --head --port=6379 --num-cpus=0 --dashboard-host=0.0.0.0
    --autoscaling-config=~/ray_bootstrap_config.yaml
# One simulation actor per physical core: replace 16 with the machine's
# physical core count (`lscpu -p=CORE | grep -v '^#' | sort -u | wc -l`).
worker_start_ray_commands:
  - ray stop
  - >-
    ulimit -n 65536;
    RAY_AUTH_MODE=token ray start --address=$RAY_HEAD_IP:6379 --num-cpus=16
