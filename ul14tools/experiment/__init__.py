"""Experiment plans: the paper's comparisons as one resumable run (``ul14 experiment run``)."""
