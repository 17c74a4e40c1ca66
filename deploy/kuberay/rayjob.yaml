# One DUO run at the paper's scale as a KubeRay RayJob (KubeRay v1.4.2, ray.io/v1).
#
#   kubectl apply -f deploy/kuberay/pvc.yaml
#   kubectl apply -f deploy/kuberay/rayjob.yaml
#   kubectl get rayjob duo-paper -w
#
# KubeRay creates a Ray cluster (the spec below, the same as raycluster.yaml),
# submits the entrypoint from a small submitter pod, and deletes the cluster
# when the job ends. The entrypoint runs on the Ray head, where the run
# directory (SQLite store + checkpoints) lives on the PersistentVolumeClaim of
# pvc.yaml, which outlives the job.
#
# Restarts: if the job fails (say the head pod is lost), KubeRay retries it
# up to backoffLimit times, each time with a new cluster. The entrypoint is
# written so that a retry resumes the run instead of starting a new one:
# `duo run --resume RUN` continues it from its latest checkpoint, and the
# evaluations that were in flight (PENDING) are dispatched again (see
# "Resuming" and "What survives a head-node loss" in docs/cluster.md).
#
# Validated by tests/deploy/test_kuberay_manifests.py against the RayJob CRD
# schema of KubeRay v1.4.2, with unknown fields rejected.
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: duo-paper
  labels:
    app.kubernetes.io/name: duo-cyberoctopus
spec:
  # `duo run --preset paper --address auto`, through the wrapper that turns it
  # into `duo run --resume RUN --address auto` when the volume already holds
  # an unfinished run of this configuration (deploy/resume_or_start.py).
  entrypoint: >-
    duo-resume-or-start
    duo run --preset paper --address auto --run-dir /home/ray/runs
  # Each retry creates a new RayCluster; the run resumes from the volume.
  backoffLimit: 3
  shutdownAfterJobFinishes: true
  # Keep the finished cluster for an hour, to look at it; the run directory
  # stays on the volume either way.
  ttlSecondsAfterFinished: 3600
  submissionMode: K8sJobMode
  # The submitter pod only runs `ray job submit` and follows the logs.
  submitterPodTemplate:
    metadata:
      labels:
        # admitted to the head's job API by networkpolicy.yaml
        app.kubernetes.io/name: duo-cyberoctopus
        app.kubernetes.io/component: submitter
    spec:
      restartPolicy: Never
      containers:
        - name: ray-job-submitter
          image: ghcr.io/your-org/duo-cyberoctopus:0.1.0
          env:
            # Ray token authentication (Ray >= 2.52): every Ray process and client
            # presents the token of the Secret `duo-ray-token` (create it first:
            # docs/cluster.md, "Token"). KubeRay v1.4.2 has no authOptions, so set by hand.
            - name: RAY_AUTH_MODE
              value: token
            - name: RAY_AUTH_TOKEN
              valueFrom:
                secretKeyRef:
                  name: duo-ray-token
                  key: auth_token
          resources:
            requests:
              cpu: 500m
              memory: 512Mi
            limits:
              cpu: "1"
              memory: 1Gi
  rayClusterSpec:
    rayVersion: "2.61.0"
    enableInTreeAutoscaling: false
    headGroupSpec:
      rayStartParams:
        num-cpus: "0"
        dashboard-host: "0.0.0.0"
      template:
        metadata:
          labels:
            app.kubernetes.io/name: duo-cyberoctopus
            app.kubernetes.io/component: ray-head
        spec:
          securityContext:
            fsGroup: 1000
          containers:
            - name: ray-head
              image: ghcr.io/your-org/duo-cyberoctopus:0.1.0
              imagePullPolicy: IfNotPresent
              ports:
                - containerPort: 6379
                  name: gcs-server
                - containerPort: 8265
                  name: dashboard
                - containerPort: 10001
                  name: client
              env:
                # Ray token authentication (Ray >= 2.52): every Ray process and client
                # presents the token of the Secret `duo-ray-token` (create it first:
                # docs/cluster.md, "Token"). KubeRay v1.4.2 has no authOptions, so set by hand.
                - name: RAY_AUTH_MODE
                  value: token
                - name: RAY_AUTH_TOKEN
                  valueFrom:
                    secretKeyRef:
                      name: duo-ray-token
                      key: auth_token
                # The coordinator's torch threads = the head's CPU limit. Unset, Ray
                # gives the job's driver (a child of a 0-CPU actor) OMP_NUM_THREADS=1.
                - name: OMP_NUM_THREADS
                  value: "8"
                # Where `duo runs`, `duo runs show`, `duo report` and `duo run
                # --resume` look by default, and `duo serve` (docs/api.md).
                - name: DUO_RUN_DIR
                  value: /home/ray/runs
                - name: DUO_API_RUNS_DIR
                  value: /home/ray/runs
              resources:
                requests:
                  cpu: "8"
                  memory: 32Gi
                limits:
                  cpu: "8"
                  memory: 32Gi
              volumeMounts:
                - name: duo-runs
                  mountPath: /home/ray/runs
          volumes:
            - name: duo-runs
              persistentVolumeClaim:
                claimName: duo-runs
    workerGroupSpecs:
      - groupName: sim
        replicas: 8
        minReplicas: 8
        maxReplicas: 8
        rayStartParams:
          num-cpus: "16"
        template:
          metadata:
            labels:
              app.kubernetes.io/name: duo-cyberoctopus
              app.kubernetes.io/component: ray-worker
          spec:
            containers:
              - name: ray-worker
                image: ghcr.io/your-org/duo-cyberoctopus:0.1.0
                imagePullPolicy: IfNotPresent
                env:
                  # Ray token authentication (Ray >= 2.52): every Ray process and client
                  # presents the token of the Secret `duo-ray-token` (create it first:
                  # docs/cluster.md, "Token"). KubeRay v1.4.2 has no authOptions, so set by hand.
                  - name: RAY_AUTH_MODE
                    value: token
                  - name: RAY_AUTH_TOKEN
                    valueFrom:
                      secretKeyRef:
                        name: duo-ray-token
                        key: auth_token
                resources:
                  requests:
                    cpu: "16"
                    memory: 32Gi
                  limits:
                    cpu: "16"
                    memory: 32Gi
