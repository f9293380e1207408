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
  # New logs (issue 6): `otpipe logs push` / `otpipe logs watch` emit otpipe.logs.arrived;
  # the trigger passes the config file the event names (its parameters are not
  # templated at deploy time, so the event template reaches the automation as written).
  - name: scheduled
    entrypoint: flows/relabel.py:relabel
    description: Label the new log files in the pipeline's inbox and append them as the next version of its labelled dataset.
    parameters:
      config: conf/quickstart.yaml
    schedules:
      - cron: "0 * * * *"
    work_pool:
      name: otpipe-process
      work_queue_name: default
  - name: on-new-logs
    entrypoint: flows/relabel.py:relabel
    description: The relabel flow, run by the event otpipe.logs.arrived.
    parameters:
      config: conf/quickstart.yaml
    triggers:
      - type: event
        name: relabel when logs arrive
        expect: ["otpipe.logs.arrived"]
        match:
          prefect.resource.id: "otpipe.inbox.*"
        parameters:
          config: "{{ event.payload.config }}"
    work_pool:
      name: otpipe-process
      work_queue_name: default
