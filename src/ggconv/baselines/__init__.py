"""Methods the paper compares with, implemented from their published descriptions."""
