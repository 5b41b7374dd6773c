# A Ray cluster launcher file (`ray up docker/cluster.yaml`) on AWS: a CPU head that runs
# the driver (`intact run`) and MLflow's sqlite file, and GPU workers for training cells and
# evaluations. Every node runs the project's CUDA image, so driver and workers share one
# Ray, one Python and one copy of the code. Validated here with Ray's own schema check
# (tests/test_deploy.py); not launched from this machine.
cluster_name: intact-matrix
max_workers: 8
upscaling_speed: 1.0
idle_timeout_minutes: 10

provider:
  type: aws
  region: us-west-2
  cache_stopped_nodes: false

auth:
  ssh_user: ubuntu

docker:
  image: intact-matrix:cuda           # built from docker/Dockerfile.cuda and pushed to your registry
  container_name: intact
  pull_before_run: true
  run_options:
    - --ulimit nofile=65536:65536
    - --env RAY_USAGE_STATS_ENABLED=0
    - --env MLFLOW_DISABLE_TELEMETRY=true

available_node_types:
  head:
    resources: {}
    node_config:
      InstanceType: m6i.2xlarge
      BlockDeviceMappings:
        - DeviceName: /dev/sda1
          Ebs: {VolumeSize: 200}
  gpu_worker:
    min_workers: 0
    max_workers: 8
    resources: {}
    node_config:
      InstanceType: g5.2xlarge          # one NVIDIA A10G
      BlockDeviceMappings:
        - DeviceName: /dev/sda1
          Ebs: {VolumeSize: 200}

head_node_type: head

# The image holds the project; nothing to copy or install on start.
file_mounts: {}
setup_commands: []
head_start_ray_commands:
  - ray stop
  - ray start --head --port=6379 --dashboard-host=0.0.0.0 --autoscaling-config=~/ray_bootstrap_config.yaml --disable-usage-stats
worker_start_ray_commands:
  - ray stop
  - ray start --address=$RAY_HEAD_IP:6379 --disable-usage-stats
