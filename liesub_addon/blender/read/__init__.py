"""Reading keyed transforms: F-curves, NLA, modifiers -> key times, poses, scales.

:mod:`.keys` reads items in one batch (:func:`.keys.read_items`); :mod:`.curves` holds
F-curves as read, with :mod:`.segments` (Blender's key segment evaluation in numpy) and
:mod:`.spins` (the played motion where keys turn by pi or more); :mod:`.animdata` the NLA
and drivers; :mod:`.scope` what a run may change (shared actions, frame ranges).
"""
