"""Pictures on top of everything: offscreen rendering, GL backend selection, figures, the demo.

The only layer that imports matplotlib or a GL backend; it renders environments it is given.
"""
