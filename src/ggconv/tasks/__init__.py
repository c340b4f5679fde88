"""The workflows the commands run, one module per task of the paper (Section 6)."""
