"""The studies: the paper's numbers, analysis and the metrics, tuning, sweeps.
"""
