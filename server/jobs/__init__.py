"""Background learning jobs: one job function, two runners (embedded processes, procrastinate).

The job function (``execute.run_job``) adapts the learning core to the database: it loads
the job and its CMPs, runs the learner with a callback that persists every iteration, and
writes the result. The runners only decide where it runs.
"""
