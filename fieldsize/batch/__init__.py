"""Many recordings in one `fieldsize survey`: each input its own run folder under --out, one batch manifest.

- `inputs`: what the user typed (files, folders of recordings, globs, list files) -> the inputs, one per run.
- `plan`: each input's run folder and whether it is surveyed, skipped (already complete) or refused.
- `batch_file`: --out/batch.json, the batch manifest (every run, its input, sha256, status, error).
- `task`: one survey as a picklable task, run in a worker process or on a Dask worker.
- `local`: the tasks in worker processes on this machine (--jobs); `cluster`: on a Dask scheduler (--cluster).
- `runner`: the whole batch: plan, run, record.
"""
