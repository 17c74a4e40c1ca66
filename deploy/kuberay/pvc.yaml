# The run directory of DUO on Kubernetes: the SQLite store (duo.sqlite) and
# one folder per run (config, checkpoints, figures). Mounted on the Ray head
# pod only -- the coordinator is the store's one writer -- by both
# raycluster.yaml and rayjob.yaml (use one of them at a time: ReadWriteOnce).
#
# It is not owned by any Ray object, so deleting a RayJob or RayCluster, or a
# RayJob retry creating a new cluster, leaves it and its runs in place.
#
#   kubectl apply -f deploy/kuberay/pvc.yaml
#
# Size: at the paper scale (181,800 evaluations) the 216 control values alone
# are 0.3 GB of SQLite; each checkpoint holds E + J = 16 networks, and the
# paper preset keeps the last 3. 20 GiB leaves room for several runs.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: duo-runs
  labels:
    app.kubernetes.io/name: duo-cyberoctopus
spec:
  accessModes:
    - ReadWriteOnce
  resources:
    requests:
      storage: 20Gi
  # No storageClassName: the cluster's default StorageClass is used. If you
  # name one, pick a block-backed volume with working file locks (EBS, PD,
  # Ceph RBD...): SQLite in WAL mode must not live on NFS.
