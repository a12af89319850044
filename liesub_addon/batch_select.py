"""The selection flags of the batch command (``--objects``, ``--bones``, ``--collection``,
``--all-animated``) resolved in the open file: the objects and pose bones they name, every
missing name reported at once. bpy is imported by the function that reads the file."""

from __future__ import annotations

import fnmatch

from .batch_report import BatchError


def _is_pattern(name: str) -> bool:
    return any(c in name for c in "*?[")


def _match(names, pattern: str) -> list:
    return [n for n in names if fnmatch.fnmatchcase(n, pattern)]


def find_items(args, api) -> list:
    """The objects and pose bones the selection flags name in the open file, in the order
    of the flags (duplicates dropped); every missing name reported at once (exit 2).

    Patterns (``*``, ``?``, ``[...]``) match the names of the file's own objects (not those
    linked from libraries) and of pose bones; a pattern that matches nothing is missing.
    """
    import bpy

    problems, items = [], []
    local = [ob.name for ob in bpy.data.objects if ob.library is None]
    for name in args.objects:
        if _is_pattern(name):
            found = _match(local, name)
            if not found:
                problems.append(f"no object matches {name!r}")
            items.extend(bpy.data.objects[n] for n in found)
        elif bpy.data.objects.get(name) is None:
            problems.append(f"object {name!r} not found")
        else:
            items.append(bpy.data.objects[name])
    for spec in args.bones:
        arm_name, _, bone_name = spec.partition(":")
        if _is_pattern(arm_name):
            arms = [bpy.data.objects[n] for n in _match(local, arm_name)
                    if bpy.data.objects[n].type == "ARMATURE"]
            if not arms:
                problems.append(f"no armature matches {arm_name!r} (of --bones {spec!r})")
        else:
            arm = bpy.data.objects.get(arm_name)
            arms = []
            if arm is None:
                problems.append(f"armature object {arm_name!r} (of --bones {spec!r}) not found")
            elif arm.type != "ARMATURE":
                problems.append(f"object {arm_name!r} (of --bones {spec!r}) is not an armature")
            else:
                arms = [arm]
        found = []
        for arm in arms:
            names = [pb.name for pb in arm.pose.bones]
            found.extend(arm.pose.bones[n] for n in (
                _match(names, bone_name) if _is_pattern(bone_name) else
                [bone_name] if bone_name in names else []))
        if arms and not found:
            where = ", ".join(repr(a.name) for a in arms)
            problems.append(f"no bone matches {bone_name!r} in armature {where}"
                            if _is_pattern(bone_name) else
                            f"bone {bone_name!r} not found in armature {where}")
        items.extend(found)
    scope = []
    for name in args.collection:
        coll = bpy.data.collections.get(name)
        if coll is None:
            problems.append(f"collection {name!r} not found")
        else:
            scope.extend(sorted(coll.all_objects, key=lambda ob: ob.name))
    if args.all_animated:
        items.extend(api.animated_items(scope if args.collection else None))
    else:
        items.extend(scope)
    if problems:
        raise BatchError("; ".join(problems))
    return api.resolve_items(items)
