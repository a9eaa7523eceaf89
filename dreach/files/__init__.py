"""The files dreach writes and reads: the one atomic writer and bounded reads (io), owned output
directories with their manifest (outdir), and the signals that stop a run cleanly (signals)."""
