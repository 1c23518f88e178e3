# The sharded pipeline as Kubernetes Jobs (apply one after the other, waiting for each:
#   kubectl apply -f k8s_pipeline.yaml --selector step=extract && kubectl wait --for=condition=complete job/dedode-extract ...).
# The Indexed Jobs give each pod JOB_COMPLETION_INDEX (0 .. completions - 1); the shard
# count is given once, as DEDODE_SHARD_COUNT = completions. /data is a shared volume with
# images/ and out/; the image holds dedode (e.g. built from this repository) and colmap.
apiVersion: batch/v1
kind: Job
metadata:
  name: dedode-extract
  labels: {step: extract}
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: dedode
          image: dedode:latest
          command: ["bash", "/opt/dedode/examples/cluster/pipeline_step.sh", "extract", "/data/images", "/data/out"]
          env:
            - {name: DEDODE_SHARD_COUNT, value: "8"}  # = completions
          resources: {requests: {cpu: "8", memory: 16Gi}}
          volumeMounts: [{name: data, mountPath: /data}]
      volumes: [{name: data, persistentVolumeClaim: {claimName: dedode-data}}]
---
apiVersion: batch/v1
kind: Job
metadata:
  name: dedode-merge-features
  labels: {step: merge-features}
spec:
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: dedode
          image: dedode:latest
          command: ["bash", "/opt/dedode/examples/cluster/pipeline_step.sh", "merge-features", "/data/out"]
          volumeMounts: [{name: data, mountPath: /data}]
      volumes: [{name: data, persistentVolumeClaim: {claimName: dedode-data}}]
---
apiVersion: batch/v1
kind: Job
metadata:
  name: dedode-match
  labels: {step: match}
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: dedode
          image: dedode:latest
          command: ["bash", "/opt/dedode/examples/cluster/pipeline_step.sh", "match", "/data/out"]
          env:
            - {name: DEDODE_SHARD_COUNT, value: "8"}  # = completions
          resources: {requests: {cpu: "8", memory: 16Gi}}
          volumeMounts: [{name: data, mountPath: /data}]
      volumes: [{name: data, persistentVolumeClaim: {claimName: dedode-data}}]
---
apiVersion: batch/v1
kind: Job
metadata:
  name: dedode-finish
  labels: {step: finish}
spec:
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: dedode
          image: dedode:latest
          command: ["bash", "/opt/dedode/examples/cluster/pipeline_step.sh", "finish", "/data/images", "/data/out"]
          volumeMounts: [{name: data, mountPath: /data}]
      volumes: [{name: data, persistentVolumeClaim: {claimName: dedode-data}}]
