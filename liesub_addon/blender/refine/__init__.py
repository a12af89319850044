"""Refining: items read -> the core's subdivision -> refined items, planned before anything is
written (:mod:`.plan`).
"""
