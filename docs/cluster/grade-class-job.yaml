# Grade a class on Kubernetes: an Indexed Job of N completions, each grading its part of the class
# (JOB_COMPLETION_INDEX is the part; --shard /N says how many), then a Job that merges the parts.
# The image: docs/cluster/Containerfile. The class and the graded folder: volumes every pod
# mounts (ReadOnlyMany and ReadWriteMany claims, e.g. NFS). Apply the first Job, wait for it,
# then the second:
#   kubectl apply -f grade-class-job.yaml          (both Jobs; the merge waits for the grading)
#   kubectl wait --for=condition=complete job/grade-class --timeout=4h
#   kubectl logs job/merge-class
apiVersion: batch/v1
kind: Job
metadata:
  name: grade-class
spec:
  completionMode: Indexed
  completions: 20 # N: keep it equal to --shard /N below
  parallelism: 20
  backoffLimit: 40 # a failed pod is retried; its shard resumes what it had graded
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: grade
          image: lab-grader:latest
          args: ["batch", "/class", "--out", "/graded", "--shard", "/20", "-j", "2"]
          resources:
            requests: { cpu: "2", memory: 10Gi }
            limits: { cpu: "2", memory: 10Gi }
          # bubblewrap needs user namespaces and its own /proc inside the pod: an unconfined
          # seccomp and AppArmor profile, and an unmasked /proc (hostUsers: false). Where the
          # cluster allows none of it, add "--isolation", "user" to args: the kernels then run
          # as the image's `student`, and the class volume must not be readable by others.
          securityContext:
            seccompProfile: { type: Unconfined }
            appArmorProfile: { type: Unconfined }
            procMount: Unmasked
          volumeMounts:
            - { name: class, mountPath: /class, readOnly: true }
            - { name: graded, mountPath: /graded }
      hostUsers: false
      volumes:
        - name: class
          persistentVolumeClaim: { claimName: class-submissions, readOnly: true }
        - name: graded
          persistentVolumeClaim: { claimName: class-graded }
---
apiVersion: batch/v1
kind: Job
metadata:
  name: merge-class
spec:
  backoffLimit: 60 # `merge` exits 1 while a shard has not finished: retried until all have
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: lab-grader:latest
          args: ["merge", "/graded"]
          volumeMounts:
            - { name: graded, mountPath: /graded }
      volumes:
        - name: graded
          persistentVolumeClaim: { claimName: class-graded }
