"""The controller: the one table of valid ranges, the gains, the law (HIC + DLS + JLA with its
safety layer) and the device tick's graph.
"""
