# A KubeRay RayCluster: a CPU head (the driver runs here: `kubectl exec` in and
# `intact run MATRIX`, or submit with the Jobs API on port 8265) and a GPU worker group
# that scales from 0. Needs the KubeRay operator and the NVIDIA device plugin. The image is
# docker/Dockerfile.cuda pushed to your registry. Checked by tests/test_deploy.py (fields,
# image tags, GPU requests); not applied from this machine.
apiVersion: ray.io/v1
kind: RayCluster
metadata:
  name: intact-matrix
spec:
  rayVersion: "2.61.0"
  enableInTreeAutoscaling: true
  headGroupSpec:
    rayStartParams:
      dashboard-host: "0.0.0.0"
      num-cpus: "0"                     # the head schedules no jobs: the driver and MLflow live here
    template:
      spec:
        containers:
          - name: ray-head
            image: intact-matrix:cuda   # FROM rayproject/ray:2.61.0-py311-gpu
            env:
              - {name: RAY_USAGE_STATS_ENABLED, value: "0"}
              - {name: MLFLOW_DISABLE_TELEMETRY, value: "true"}
              - {name: MUJOCO_GL, value: egl}
            ports:
              - {containerPort: 6379, name: gcs}
              - {containerPort: 8265, name: dashboard}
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
      replicas: 0
      minReplicas: 0
      maxReplicas: 8
      rayStartParams: {}
      template:
        spec:
          containers:
            - name: ray-worker
              image: intact-matrix:cuda
              env:
                - {name: RAY_USAGE_STATS_ENABLED, value: "0"}
                - {name: MUJOCO_GL, value: egl}
              resources:
                requests: {cpu: "8", memory: 32Gi, nvidia.com/gpu: "1"}
                limits: {cpu: "8", memory: 32Gi, nvidia.com/gpu: "1"}
              volumeMounts:
                - {name: store, mountPath: /store}
          volumes:
            - name: store
              persistentVolumeClaim: {claimName: intact-store}
          tolerations:
            - {key: nvidia.com/gpu, operator: Exists, effect: NoSchedule}
