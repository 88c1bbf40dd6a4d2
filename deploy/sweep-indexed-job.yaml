# A sweep too big for one machine, as a Kubernetes Indexed Job: pod I of N runs
# `occsim run sweep.json --shard I/N` (occsim reads I from JOB_COMPLETION_INDEX, which the
# Job controller sets in each pod) and writes its shard result to a shared volume.
# Merge when the Job completes: see deploy/README.md.
#
#   kubectl create configmap occsim-sweep-spec --from-file=sweep.json=examples/paper_fig10_11_speed_sweep.json
#   kubectl apply -f deploy/sweep-indexed-job.yaml
#   kubectl wait --for=condition=complete job/occsim-sweep --timeout=1h
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: occsim-results
spec:
  # Every shard pod writes here; ReadWriteMany so pods on different nodes can.
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 1Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: occsim-sweep
spec:
  completionMode: Indexed
  # N: the shard count. Keep it equal to the N in --shard below.
  completions: 8
  parallelism: 8
  # A failed shard is retried on its own; the others keep their results.
  backoffLimitPerIndex: 2
  maxFailedIndexes: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: occsim
          # The image built from the repository's Dockerfile (occsim at /usr/local/bin).
          image: occsim:latest
          command: ["/bin/sh", "-c"]
          # "0" in --shard 0/8 is a placeholder: JOB_COMPLETION_INDEX gives each pod its index.
          # Write to a temporary name and rename, so a half-written file is never merged.
          args:
            - >-
              occsim run /spec/sweep.json --shard 0/8
              > /results/shard-$JOB_COMPLETION_INDEX.json.part
              && mv /results/shard-$JOB_COMPLETION_INDEX.json.part /results/shard-$JOB_COMPLETION_INDEX.json
          resources:
            requests:
              cpu: "2"
              memory: 512Mi
          volumeMounts:
            - name: spec
              mountPath: /spec
              readOnly: true
            - name: results
              mountPath: /results
      volumes:
        - name: spec
          configMap:
            name: occsim-sweep-spec
        - name: results
          persistentVolumeClaim:
            claimName: occsim-results
