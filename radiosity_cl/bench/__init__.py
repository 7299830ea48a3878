"""Benchmarks: speed against error across scenes x methods x settings x devices.

Why: users want to know, for their scene and device, which method gives the least error for
the time they have. ``radiosity-cl bench`` (:mod:`.cli`) runs a fixed-work suite
(:mod:`.runner`), scores every image against the scene's reference (:mod:`.metrics`), writes
JSON rows with provenance (:mod:`.schema`) and a Markdown summary with PNG plots
(:mod:`.report`), and can compare a run against a baseline (:mod:`.compare`).
"""
