"""Pictures: plots, the animation and the live explorer.
"""
