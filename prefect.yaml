# `prefect deploy --all` registers the deployments on a process work pool; start a
# worker with `prefect worker start --pool otpipe-process`.  `make serve` is the
# no-work-pool alternative (flow.serve) used by the demo and the tests.
name: otpipe
prefect-version: 3.9.4

pull:
  - prefect.deployments.steps.set_working_directory:
      directory: "{{ $OTPIPE_REPO | default('.') }}"

deployments:
  - name: default
    entrypoint: flows/label_and_train.py:label_and_train
    description: Label a reward-free dataset by optimal transport against expert demos, train IQL, evaluate.
    parameters:
      config: conf/quickstart.yaml
      overrides: {}
    work_pool:
      name: otpipe-process
      work_queue_name: default
