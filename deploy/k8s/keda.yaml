# Scales the daemons (radbake.yaml) on the job queue: KEDA reads the NATS server's monitoring
# endpoint (/jsz) and takes, for the consumer radbake-bakers of the stream RADBAKE_QUEUE, the jobs
# not yet delivered plus those delivered and not yet acked (being baked). The Deployment gets
# about that many over lagThreshold pods. Needs KEDA (keda.sh) in the cluster.
apiVersion: keda.sh/v1alpha1
kind: ScaledObject
metadata:
  name: radbake
  namespace: radbake
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: radbake
  pollingInterval: 15
  # Five quiet minutes before scaling down: a queue that refills soon keeps its warm daemons
  # (their pipeline caches, their GPU contexts).
  cooldownPeriod: 300
  # At least one: the daemons are also the farm's API and web page. With none, a client could not
  # submit the job that would wake them.
  minReplicaCount: 1
  # No more than the GPUs the cluster can give the farm.
  maxReplicaCount: 8
  advanced:
    horizontalPodAutoscalerConfig:
      behavior:
        # One pod at a time, every two minutes: each one drains (up to
        # terminationGracePeriodSeconds) and its bakes go back to the queue for the others.
        scaleDown:
          stabilizationWindowSeconds: 300
          policies:
            - type: Pods
              value: 1
              periodSeconds: 120
  triggers:
    - type: nats-jetstream
      metadata:
        # The client Service of nats.yaml, by its cluster DNS name (KEDA runs in its own
        # namespace). For a NATS cluster point it at the headless Service
        # (nats-headless.radbake.svc.cluster.local:8222): KEDA then asks each server by its pod name.
        natsServerMonitoringEndpoint: "nats.radbake.svc.cluster.local:8222"
        # The default account of a server without accounts configured.
        account: "$G"
        stream: "RADBAKE_QUEUE"
        consumer: "radbake-bakers"
        # Jobs per pod: each daemon bakes one at a time (--gpu-contexts 1), so one job waiting or
        # baking asks for one pod.
        lagThreshold: "1"
        activationLagThreshold: "0"
        useHttps: "false"
