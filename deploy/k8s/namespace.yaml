# The farm's namespace. The KEDA trigger (keda.yaml) names the NATS Service by its cluster DNS name,
# nats.radbake.svc.cluster.local: another namespace means changing it there too.
apiVersion: v1
kind: Namespace
metadata:
  name: radbake
