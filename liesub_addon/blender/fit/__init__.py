"""The Blender side of fitting control poses to dense keys: :mod:`.plan` (dense input read,
fitted, written), :mod:`.chains` (fitted bones' error through their armature) and
:mod:`.run` (one fit run and its report).
"""
