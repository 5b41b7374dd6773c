# A KubeRay RayJob: a cluster made for one matrix and torn down after it. The entrypoint is
# the same `intact run` as on a laptop; the store is the shared volume (an object store
# once the store speaks S3). Checked by tests/test_deploy.py; not applied from this machine.
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: intact-paper-factorial
spec:
  entrypoint: intact run matrices/paper-factorial.yaml --store /store/paper-factorial --no-progress
  shutdownAfterJobFinishes: true
  ttlSecondsAfterFinished: 3600
  runtimeEnvYAML: |
    env_vars:
      MUJOCO_GL: egl
      RAY_USAGE_STATS_ENABLED: "0"
      MLFLOW_DISABLE_TELEMETRY: "true"
  rayClusterSpec:
    rayVersion: "2.61.0"
    headGroupSpec:
      rayStartParams:
        dashboard-host: "0.0.0.0"
        num-cpus: "0"
      template:
        spec:
          containers:
            - name: ray-head
              image: intact-matrix:cuda   # FROM rayproject/ray:2.61.0-py311-gpu
              resources:
                requests: {cpu: "4", memory: 16Gi}
                limits: {cpu: "4", memory: 16Gi}
              volumeMounts:
                - {name: store, mountPath: /store}
          volumes:
            - name: store
              persistentVolumeClaim: {claimName: intact-store}
    workerGroupSpecs:
      - groupName: gpu
        replicas: 2
        minReplicas: 0
        maxReplicas: 8
        rayStartParams: {}
        template:
          spec:
            containers:
              - name: ray-worker
                image: intact-matrix:cuda
                resources:
                  requests: {cpu: "8", memory: 32Gi, nvidia.com/gpu: "1"}
                  limits: {cpu: "8", memory: 32Gi, nvidia.com/gpu: "1"}
                volumeMounts:
                  - {name: store, mountPath: /store}
            volumes:
              - name: store
                persistentVolumeClaim: {claimName: intact-store}
