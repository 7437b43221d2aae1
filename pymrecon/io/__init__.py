"""Files: scenario files, exports of forward runs and reconstructions, checkpoints, run
folders, strict JSON and atomic writes."""
