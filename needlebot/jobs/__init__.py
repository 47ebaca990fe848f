"""Many independent jobs: the one process pool (:mod:`.pool`) and the runner that writes each
job's result atomically and resumes (:mod:`.runner`)."""
