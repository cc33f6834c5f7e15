# NATS with JetStream: the farm's job queue (the work-queue stream RADBAKE_QUEUE, consumer
# radbake-bakers), and the KV buckets every daemon reads job status, idempotency keys and results
# from (radbake_jobs, radbake_keys, radbake_blobs). The daemons create the stream, consumer and
# buckets when they first connect; NATS only needs JetStream on, on storage that outlives the pod.
#
# One server. A three-server JetStream cluster (replicated streams, a server may be lost) needs the
# cluster block of a config file and routes between the pods; NATS's own Helm chart does that, and
# the daemons and KEDA then point at its Services instead of these.
---
# The StatefulSet's governing Service: a stable DNS name per pod (nats-0.nats-headless), which a
# cluster's routes and KEDA's per-server queries use.
apiVersion: v1
kind: Service
metadata:
  name: nats-headless
  namespace: radbake
  labels:
    app.kubernetes.io/name: nats
spec:
  clusterIP: None
  # Pods are addressable before they are ready, so that a cluster's servers can find each other.
  publishNotReadyAddresses: true
  selector:
    app.kubernetes.io/name: nats
  ports:
    - name: client
      port: 4222
      targetPort: client
    - name: monitor
      port: 8222
      targetPort: monitor
---
# What clients use: nats://nats:4222 for the daemons (radbake.yaml), nats.radbake.svc:8222 (the
# monitoring endpoint, /jsz) for KEDA (keda.yaml).
apiVersion: v1
kind: Service
metadata:
  name: nats
  namespace: radbake
  labels:
    app.kubernetes.io/name: nats
spec:
  selector:
    app.kubernetes.io/name: nats
  ports:
    - name: client
      port: 4222
      targetPort: client
    - name: monitor
      port: 8222
      targetPort: monitor
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: nats
  namespace: radbake
  labels:
    app.kubernetes.io/name: nats
spec:
  serviceName: nats-headless
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: nats
  template:
    metadata:
      labels:
        app.kubernetes.io/name: nats
    spec:
      # NATS stops gracefully on SIGTERM (clients are told, the store is flushed).
      terminationGracePeriodSeconds: 60
      securityContext:
        runAsNonRoot: true
        runAsUser: 1000
        runAsGroup: 1000
        # The PVC's files are group-owned by this group, so the non-root server can write them.
        fsGroup: 1000
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: nats
          image: docker.io/library/nats:2.10-alpine
          args:
            # A stable server name (the pod's): JetStream keeps its identity across restarts.
            - --name
            - $(POD_NAME)
            # JetStream on, its store on the PVC below: the queue, the KV buckets and the result
            # chunks survive a restart of the server, and of the pod.
            - -js
            - -sd
            - /data
            # The monitoring port: /healthz for the probes, /jsz (stream and consumer state: the
            # pending count) for KEDA.
            - -m
            - "8222"
          env:
            - name: POD_NAME
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
          ports:
            - name: client
              containerPort: 4222
            - name: monitor
              containerPort: 8222
          # Recovering a large store takes a while after a restart: the startup probe gives it five
          # minutes before the liveness probe may restart it.
          startupProbe:
            httpGet:
              path: /healthz
              port: monitor
            periodSeconds: 5
            failureThreshold: 60
          livenessProbe:
            httpGet:
              path: /healthz?js-enabled-only=true
              port: monitor
            periodSeconds: 10
            failureThreshold: 3
          readinessProbe:
            httpGet:
              path: /healthz
              port: monitor
            periodSeconds: 5
          resources:
            requests:
              cpu: 250m
              memory: 256Mi
            limits:
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /data
  # One PersistentVolumeClaim per server pod, kept when the pod is replaced (and when the
  # StatefulSet is deleted: remove data-nats-0 by hand to start the queue afresh).
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        # The results live here too (the radbake_blobs bucket, in chunks, with the scenes and checkpoints): size it for the
        # results kept, plus the queue.
        resources:
          requests:
            storage: 20Gi
