"""Writing dense keys: (times, poses, scales) -> F-curves, in one batch.

:mod:`.keys` plans and writes items (:func:`.keys.write_items`); :mod:`.keyframes`
rewrites the keys of one F-curve in bulk.
"""
