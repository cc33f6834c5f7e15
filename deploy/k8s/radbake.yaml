# The baking daemons: a Deployment of radbake-server pods, one GPU each, all pulling jobs from the
# NATS JetStream queue (nats.yaml), and a Service in front of them. Any daemon answers for any job
# (status, cancel, events, results), so the Service needs no session affinity. KEDA (keda.yaml)
# sets the number of pods from the queue's length.
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: radbake
  namespace: radbake
  labels:
    app.kubernetes.io/name: radbake
spec:
  # No replicas: KEDA's HorizontalPodAutoscaler owns the count, and an `apply` of this file would
  # otherwise reset it.
  selector:
    matchLabels:
      app.kubernetes.io/name: radbake
  strategy:
    type: RollingUpdate
    rollingUpdate:
      # A new pod before an old one drains: on a full cluster it waits for a GPU.
      maxSurge: 1
      maxUnavailable: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: radbake
    spec:
      # SIGTERM drains: /readyz turns 503 (the Service stops sending new requests), running bakes
      # stop at their next iteration, are handed back to the queue without spending one of their
      # delivery attempts, and the process exits 0. An iteration of a large scene takes tens of
      # seconds: two minutes before the kubelet kills it.
      terminationGracePeriodSeconds: 120
      # Where the NVIDIA runtime is not the node's default (some GPU operator installs):
      # runtimeClassName: nvidia
      securityContext:
        runAsNonRoot: true
        # The image's user (deploy/container/Containerfile).
        runAsUser: 10001
        runAsGroup: 10001
        # The token Secret's files and the emptyDirs are group-owned by this group.
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      # GPU nodes are often tainted so that only pods asking for a GPU land there.
      tolerations:
        - key: nvidia.com/gpu
          operator: Exists
          effect: NoSchedule
      containers:
        - name: radbake
          # deploy/container/Containerfile.nvidia; kustomization.yaml maps the name to a registry.
          image: radbake-nvidia
          args:
            - --listen
            - 0.0.0.0:8765
            # Per pod, scratch: the upload, the bake's checkpoint and the pipeline cache. Status,
            # idempotency keys and results are in NATS, where every daemon reads them.
            - --data-dir
            - /var/lib/radbake
            - --queue
            - nats://nats:4222
            # Every /v1 request needs "Authorization: Bearer TOKEN" for a token of this file
            # (the Secret below); /livez and /readyz stay open for the probes.
            - --auth-token-file
            - /etc/radbake/auth/tokens
            # One bake at a time per GPU: KEDA's lagThreshold (keda.yaml) counts on it.
            - --gpu-contexts
            - "1"
            - --web-dir
            - /usr/local/share/radbake/web
            # TLS in the pod (else terminate it at the Ingress): mount a kubernetes.io/tls Secret at
            # /etc/radbake/tls, add "--tls-cert /etc/radbake/tls/tls.crt --tls-key
            # /etc/radbake/tls/tls.key", and set the probes' scheme to HTTPS.
          ports:
            - name: http
              containerPort: 8765
          resources:
            limits:
              # One GPU per pod, from the NVIDIA device plugin; it also sets NVIDIA_VISIBLE_DEVICES
              # to that GPU for the container runtime.
              nvidia.com/gpu: 1
              memory: 24Gi
            requests:
              cpu: "2"
              memory: 8Gi
          # Start-up reads the data directory and makes the GPU contexts: up to five minutes.
          startupProbe:
            httpGet:
              path: /livez
              port: http
            periodSeconds: 5
            failureThreshold: 60
          # 200 while the process serves HTTP, also while it drains.
          livenessProbe:
            httpGet:
              path: /livez
              port: http
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 3
          # 503 while draining or without a GPU context: no traffic to this pod then.
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            timeoutSeconds: 5
            failureThreshold: 2
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /var/lib/radbake
            - name: auth
              mountPath: /etc/radbake/auth
              readOnly: true
            # The drivers' shader caches (XDG_CACHE_HOME in the image) and /tmp: the root file
            # system is read-only.
            - name: cache
              mountPath: /var/cache/radbake
            - name: tmp
              mountPath: /tmp
      volumes:
        # Gone with the pod, and nothing is lost with it: this holds only working copies (the
        # upload being read, the bake's scene, fetched results). The jobs, their checkpoints and
        # results are in NATS, so a bake whose pod goes mid-way resumes on another daemon.
        - name: data
          emptyDir:
            sizeLimit: 50Gi
        # kubectl -n radbake create secret generic radbake-tokens --from-file=tokens=./tokens
        # (one token per line, or sha256:<hex> of one). Every daemon of the farm shares it.
        - name: auth
          secret:
            secretName: radbake-tokens
            defaultMode: 0440
        - name: cache
          emptyDir:
            sizeLimit: 2Gi
        - name: tmp
          emptyDir:
            sizeLimit: 1Gi
---
# The farm's one address: the job API, the event WebSocket and the web page, on any ready daemon.
apiVersion: v1
kind: Service
metadata:
  name: radbake
  namespace: radbake
  labels:
    app.kubernetes.io/name: radbake
spec:
  selector:
    app.kubernetes.io/name: radbake
  ports:
    - name: http
      port: 8765
      targetPort: http
