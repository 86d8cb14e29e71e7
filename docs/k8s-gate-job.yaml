# Field-session corpus gate as a Kubernetes Indexed Job: one pod per shard.
apiVersion: batch/v1
kind: Job
metadata:
  name: ballrig-corpus-gate
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimit: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: gate
          image: registry.example/ballrig:release   # an image with ballrig and the corpus budget file
          resources:
            requests: { cpu: "2", memory: "4Gi" }   # the rig's two cores: replayer and tracker
            limits: { cpu: "2", memory: "4Gi" }
          command: ["/bin/sh", "-c"]
          args:
            - >
              i=$((JOB_COMPLETION_INDEX + 1));
              ballrig gate --budgets /corpus/corpus.toml --profile rig
              --shard $i/4 --results /results/shard-$i --junit /results/gate-$i.xml;
              code=$?; [ $code -le 1 ] || exit $code; exit 0
          volumeMounts:
            - { name: corpus, mountPath: /corpus, readOnly: true }
            - { name: results, mountPath: /results }
      volumes:
        - name: corpus
          persistentVolumeClaim: { claimName: field-sessions }
        - name: results
          persistentVolumeClaim: { claimName: gate-results }
