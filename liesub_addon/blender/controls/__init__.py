"""Control poses: :mod:`.links` (the saved link between control keys and refined motion)
and :mod:`.derive` (refine, apply, edit, restore, freeze through the control keys).
"""
