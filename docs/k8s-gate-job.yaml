# A corpus (ballrig corpus, docs/ci.md) as a Kubernetes Indexed Job: one pod
# per shard of its cells, into a shared volume; `ballrig report merge` over
# the shard folders follows (the CI step in docs/ci.md). A pod that fails is
# run again for its index: done cells (results and key both there) are
# skipped, so a retry does only what was left.
apiVersion: batch/v1
kind: Job
metadata:
  name: ballrig-corpus-gate
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: gate
          image: registry.example/ballrig:release   # an image with ballrig
          resources:
            requests: { cpu: "2", memory: "4Gi" }   # the rig's two cores: replayer and tracker
            limits: { cpu: "2", memory: "4Gi" }
          command: ["/bin/sh", "-c"]
          args:
            - >
              i=$((JOB_COMPLETION_INDEX + 1));
              ballrig corpus run /corpus/corpus.toml --shard $i/4 --results /results/shard-$i
          volumeMounts:
            - { name: corpus, mountPath: /corpus, readOnly: true }
            - { name: results, mountPath: /results }
      volumes:
        - name: corpus
          persistentVolumeClaim: { claimName: field-sessions }
        - name: results
          persistentVolumeClaim: { claimName: gate-results }
