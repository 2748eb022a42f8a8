"""Evaluation: episode roll-outs, flocking metrics, the Table 2 runner and report, the study."""
