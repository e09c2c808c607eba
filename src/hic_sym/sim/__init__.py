"""The closed loop: the wall, the references, the scenarios, the closed-loop graphs, the loaded
library, runs and their results, ``simulate``, and the device runtime.
"""
