"""The files dreach writes and reads: the one atomic writer and bounded reads (io), owned output
directories with their manifest (outdir), the signals that stop a run cleanly (signals), and the
per-user cache folder with the default datasets (cache)."""
