# A Kubernetes Indexed Job over the shards of a bench plan: pod I of N runs shard I/N
# (JOB_COMPLETION_INDEX, with the count in INSTRUCTNAV_SHARDS), all writing into one shared volume.
# A pod that fails is retried with --resume, so it continues where it stopped.
#
#   kubectl apply -f bench/k8s-job.yaml
#   kubectl wait --for=condition=complete job/instructnav-bench-table1 --timeout=24h
#   # then, from any pod mounting the volume:
#   instructnav bench report /results/table1 --out /results/table1/report
#
# The image is any image with the instructnav binary, the repository's bench/, config/ and
# models/weights/ (models/fetch-weights) at /instructnav. Keep completions, parallelism and
# INSTRUCTNAV_SHARDS equal.
apiVersion: batch/v1
kind: Job
metadata:
  name: instructnav-bench-table1
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: bench
          image: instructnav:latest
          workingDir: /instructnav
          command: ["instructnav", "bench", "run", "--plan", "bench/table1.toml",
                    "--out", "/results/table1", "--jobs", "8", "--resume"]
          env:
            - name: INSTRUCTNAV_SHARDS
              value: "8"
            # GPT rows: the key from a secret; cells whose key is absent are skipped.
            - name: OPENAI_API_KEY
              valueFrom:
                secretKeyRef: {name: openai, key: api-key, optional: true}
          resources:
            requests: {cpu: "8", memory: 16Gi}
            limits: {memory: 16Gi}
          volumeMounts:
            - {name: results, mountPath: /results}
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: instructnav-results
