# The baking farm on Kubernetes (docs/farm.md "A cluster"):
#
#   kubectl -n radbake create secret generic radbake-tokens --from-file=tokens=./tokens
#   kubectl apply -k deploy/k8s/
#
# Needs the NVIDIA device plugin (or the GPU operator) for nvidia.com/gpu, and KEDA for keda.yaml.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: radbake
resources:
  - namespace.yaml
  - nats.yaml
  - radbake.yaml
  - keda.yaml
# The image built from deploy/container/Containerfile.nvidia, pushed where the cluster pulls from:
# set newName (and newTag) to it.
images:
  - name: radbake-nvidia
    newName: registry.example.com/radbake-nvidia
    newTag: latest
