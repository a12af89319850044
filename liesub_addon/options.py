"""The one table of refine options; every surface that shows an option is generated from it.

The operators ``anim.liesub_subdivide`` and ``anim.liesub_fit`` (their properties and redo
panels: each has the options of its operation, :attr:`Option.operations`), the add-on
preferences and ``WindowManager.liesub`` (every option; the sidebar panel draws each
operation's), the batch command's flags and the :class:`~liesub_addon.run_options.Options`
type of a run all read :data:`OPTIONS`. No bpy and no import of the package here: the batch
entry reads this file before Blender is imported.

Defaults per operation. An option may have a default of its own for the fit
(:attr:`Option.fit_default`: the scheme, the group and the end rule; fitting needs far fewer
control poses with the four-point scheme, extrapolated ends and SO(3) x R3). Such an
option's ``default`` stays the Refine Keys one; the settings blocks hold the fit's value
apart (:data:`FIT_SETTINGS`: ``fit_scheme``, ...), so the two operations' choices are
independent.

Tension limit. Both tension schemes share one tension property on the operator, so they share
one range, 0 to :data:`TENSION_MAX` = 1/4, on every surface. 1/4 is the classical
convergence bound of the four-point scheme (Dyn, Levin and Gregory: the differences contract
for ``|w| < 1/4``; C1 for ``0 < w < (sqrt(5) - 1)/8 ~ 0.1545``), so every value a four-point
user may want is in range. The dual four-point scheme (C2 at its standard 1/128) loses its
smoothness guarantee well below 1/4 (Theorem 5 shows continuity up to about 0.1); a tighter
bound for it alone cannot be expressed by the one operator property, and the Theorem 5
verdict shown beside the value (redo panel, sidebar, report) says what it guarantees.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass
from fractions import Fraction

#: Largest tension w of the four-point and the dual four-point scheme (see above).
TENSION_MAX = 0.25

#: Largest frame number Blender accepts (MAXFRAME), the limit of the custom frame range.
MAX_FRAME = 1048574


@dataclass(frozen=True, slots=True)
class EnumItem:
    """One value of an enum option: ``(identifier, label, description)`` as Blender wants."""

    identifier: str
    label: str
    description: str


@dataclass(frozen=True, slots=True)
class Option:
    """One refine option.

    ``name`` is the operator keyword, the settings property and the field of
    :class:`liesub_addon.run_options.Options`; ``schemes`` the scheme identifiers it applies to
    (empty: every scheme). ``flag`` is the batch command's flag; ``help`` its help text
    (enum values are spelled in lower case there). ``affects_preview``: a change of the
    setting recomputes the preview. ``shown_when`` ``(option name, value)``: the panels draw
    it only while that option has that value, or one of them when the value is a tuple (the
    custom frame range's start and end; the end rule of the interpolatory schemes). An
    option shown for some schemes only (``shown_when`` on ``scheme``) means nothing to the
    others: :func:`.option_checks.check_options` and the batch command refuse a value other
    than its default with them. ``fit_default``: the fit's default when it differs from ``default``
    (which is Refine Keys'); None: the same (:meth:`default_for`).
    """

    name: str
    kind: str  # "enum", "int", "float" or "bool"
    default: object
    label: str
    description: str = ""
    items: tuple[EnumItem, ...] = ()
    min: float | None = None
    max: float | None = None
    soft_max: float | None = None
    step: float | None = None  # float options: Blender's drag step (in 1/100 units)
    precision: int | None = None  # float options: digits shown
    subtype: str = "NONE"
    schemes: frozenset[str] = frozenset()
    flag: str = ""
    help: str = ""
    affects_preview: bool = True
    shown_when: tuple[str, object] | None = None
    operations: frozenset[str] = frozenset({"refine", "fit"})
    fit_default: object = None

    def default_for(self, operation: str):
        """The default of the option for ``operation`` (:data:`REFINE` or :data:`FIT`)."""
        if operation == FIT and self.fit_default is not None:
            return self.fit_default
        return self.default

    def applies_to(self, scheme: str) -> bool:
        return not self.schemes or scheme in self.schemes

    def shown_with(self, values) -> bool:
        """Whether the panels draw the option at ``values`` (an object with the current
        option values as attributes) as far as ``shown_when`` goes."""
        if self.shown_when is None:
            return True
        name, wanted = self.shown_when
        return _one_of(getattr(values, name), wanted)

    def scheme_values(self) -> tuple[str, ...]:
        """The schemes the option is shown for by ``shown_when`` (empty: not limited so)."""
        if self.shown_when is None or self.shown_when[0] != "scheme":
            return ()
        wanted = self.shown_when[1]
        return wanted if isinstance(wanted, tuple) else (wanted,)

    def belongs_to(self, operation: str) -> bool:
        """The option is one of ``operation``'s (``"refine"``: Refine Keys, ``"fit"``: Fit
        Controls)."""
        return operation in self.operations

    @property
    def identifiers(self) -> tuple[str, ...]:
        return tuple(item.identifier for item in self.items)


def _one_of(value, wanted) -> bool:
    """``value`` is ``wanted``, or one of them when ``wanted`` is a tuple."""
    return value in wanted if isinstance(wanted, tuple) else value == wanted


@dataclass(frozen=True, slots=True)
class SchemeTension:
    """A scheme with a tension: its standard value and its settings property.

    The operator has one ``tension`` property; the settings blocks (preferences,
    ``WindowManager.liesub``) keep one per scheme, so switching schemes keeps each value.
    """

    scheme: str
    standard: Fraction
    setting: str
    label: str
    description: str


# ------------------------------------------------------------------------------ schemes
SCHEME_ITEMS = (
    EnumItem("CUBIC_BSPLINE", "Cubic B-spline",
             "Approximating cubic B-spline scheme, mask (1,4,6,4,1)/8"),
    EnumItem("BSPLINE", "B-spline",
             "Approximating Lane-Riesenfeld B-spline scheme of the chosen degree"),
    EnumItem("CHAIKIN", "Chaikin",
             "Dual corner-cutting scheme (quadratic B-spline), mask (1,3,3,1)/4"),
    EnumItem("FOUR_POINT", "Four-point",
             "Interpolatory four-point scheme with a tension (Dubuc-Deslauriers at 1/16): "
             "keeps every original key"),
    EnumItem("DFH", "Dual four-point",
             "Dual four-point scheme of Dyn, Floater and Hormann with a tension "
             "(1/128 standard)"),
    EnumItem("SIX_POINT", "Six-point",
             "Interpolatory six-point Deslauriers-Dubuc scheme: keeps every original key"),
)

#: Operator scheme identifier -> core registry name (``liesub_addon.core.get_scheme``); the
#: batch command spells the schemes by their registry names.
CORE_SCHEMES = {item.identifier: item.identifier.lower() for item in SCHEME_ITEMS}

#: Core registry name -> operator scheme identifier.
SCHEME_IDENTIFIERS = {name: identifier for identifier, name in CORE_SCHEMES.items()}

TENSIONS = (
    SchemeTension("FOUR_POINT", Fraction(1, 16), "four_point_tension", "Four-point Tension",
                  "Tension w of the four-point scheme (1/16: Dubuc-Deslauriers)"),
    SchemeTension("DFH", Fraction(1, 128), "dfh_tension", "Dual Four-point Tension",
                  "Tension w of the dual four-point scheme (1/128 standard; 0 is Chaikin)"),
)

#: Scheme identifiers that take a degree / a tension.
DEGREE_SCHEMES = frozenset({"BSPLINE"})
TENSION_SCHEMES = frozenset(t.scheme for t in TENSIONS)

#: The standard tension of each scheme that has one (exact).
STANDARD_TENSION = {t.scheme: t.standard for t in TENSIONS}

#: The interpolatory schemes (they keep every key): the open-curve end rule EXTRAPOLATE is
#: theirs (an approximating scheme would no longer keep the first and the last key).
INTERPOLATORY_SCHEMES = ("FOUR_POINT", "SIX_POINT")

#: The operations an option may belong to (:attr:`Option.operations`): refining keys
#: (``anim.liesub_subdivide``) and fitting control poses to dense keys (``anim.liesub_fit``).
REFINE = "refine"
FIT = "fit"
_REFINE_ONLY = frozenset({REFINE})
_FIT_ONLY = frozenset({FIT})

#: The options that make the fit's model (``fit_model`` ``"MANUAL"``: as given; ``"AUTO"``:
#: chosen per item by :func:`liesub_addon.core.model.choose_model`, these values ignored).
MODEL_OPTIONS = ("scheme", "degree", "tension", "ends", "rounds", "group", "fit_overhang")

# ------------------------------------------------------------------------------ options
# The entries are data of one shape (neighbouring options look alike to a duplicate finder).
OPTIONS = (
    Option("fit_model", "enum", "MANUAL", "Model", items=(
        EnumItem("AUTO", "Auto",
                 "Try the schemes (four-point, cubic and degree-5 B-spline), groups, end "
                 "rules and rounds per item, and keep the one that stores the fewest numbers "
                 "within the tolerances"),
        EnumItem("MANUAL", "Manual",
                 "Fit with the scheme, group, ends, rounds and Past the Ends given here (a "
                 "script or batch command giving any of them and no model fits with them)"),
    ), flag="--fit-model",
           help="auto: choose the scheme, group, ends and rounds per item (the fewest numbers "
                "stored within the tolerances); manual: as given (the default when --scheme, "
                "--group, --ends, --rounds, --degree, --tension or --no-fit-overhang is "
                "given)",
           affects_preview=False, operations=_FIT_ONLY),
    Option("scheme", "enum", "CUBIC_BSPLINE", "Scheme", items=SCHEME_ITEMS, flag="--scheme",
           help="subdivision scheme", fit_default="FOUR_POINT"),
    Option("degree", "int", 3, "Degree",
           "Degree of the B-spline scheme (C^(degree-1) linear limit curves)",
           min=1, max=15, soft_max=9, schemes=DEGREE_SCHEMES, flag="--degree",
           help="degree of the 'bspline' scheme"),
    Option("tension", "float", STANDARD_TENSION["FOUR_POINT"], "Tension",
           "Tension w of the four-point (standard 1/16) or dual four-point (standard 1/128) "
           "scheme",
           min=0.0, max=TENSION_MAX, step=0.01, precision=6, schemes=TENSION_SCHEMES,
           flag="--tension", help="tension w of 'four_point' or 'dfh'"),
    Option("ends", "enum", "REFLECT", "Ends", items=(
        EnumItem("REFLECT", "Reflected",
                 "The open curve continues by point reflection at its first and last key: "
                 "no acceleration at the ends"),
        EnumItem("EXTRAPOLATE", "Extrapolated",
                 "The motion keeps its acceleration up to the first and last key "
                 "(interpolatory schemes only)"),
    ), flag="--ends", shown_when=("scheme", INTERPOLATORY_SCHEMES), fit_default="EXTRAPOLATE",
           help="open curves: reflect (no acceleration at the first and last key) or "
                "extrapolate (the motion keeps its acceleration up to them; four_point and "
                "six_point only)"),
    Option("rounds", "int", 3, "Rounds",
           "Subdivision rounds: each round doubles the number of keys",
           min=1, max=8, flag="--rounds", help="subdivision rounds"),
    Option("group", "enum", "SE3", "Group", items=(
        EnumItem("SE3", "SE(3)", "Rotation and translation refined together (screw motions)"),
        EnumItem("SO3_R3", "SO(3) x R3",
                 "Rotation and translation refined separately (rotation in SO(3), location "
                 "linearly)"),
    ), flag="--group", help="se3: rotation and translation together; so3_r3: separately",
           fit_default="SO3_R3"),
    Option("cyclic", "enum", "AUTO", "Cyclic", items=(
        EnumItem("AUTO", "Auto",
                 "Periodic when the transform F-curves have a Cycles modifier (or the action "
                 "is cyclic)"),
        EnumItem("ON", "On", "Treat the animation as periodic: the last key closes the cycle"),
        EnumItem("OFF", "Off", "Treat the animation as open: the first and last keys are kept"),
    ), flag="--cyclic",
           help="periodic animation: auto (Cycles modifier or cyclic action), on, off"),
    Option("key_placement", "enum", "SUBDIVISION", "Key Placement", items=(
        EnumItem("SUBDIVISION", "Subdivision",
                 "Keys at the refined times (spacing halves each round)"),
        EnumItem("FRAMES", "Whole Frames",
                 "The refined motion sampled on every whole frame (geodesic between refined "
                 "poses)"),
    ), flag="--key-placement",
           help="keys at the refined times (subdivision) or on every whole frame (frames)",
           operations=_REFINE_ONLY),
    Option("keep_original", "bool", True, "Keep Original",
           "Keep the original keys as control keys (the action stays, with a fake user; the "
           "refined keys go into a linked generated action). Off: an item that is not "
           "refined yet gets its keys replaced in place, with no link",
           flag="--no-keep-original",
           help="replace the keys in place, with no link to control keys (items not refined "
                "before)",
           affects_preview=False, operations=_REFINE_ONLY),
    # ------------------------------------------------------------ reading the keys
    Option("rotation_path", "enum", "AUTO", "Rotation Path", items=(
        EnumItem("AUTO", "Auto",
                 "Quaternion keys are poses (a quaternion and its negative are one pose, "
                 "the short way between keys); Euler and axis-angle keys follow their keyed "
                 "values, so a keyed spin (0, 360, 720 degrees) stays a spin"),
        EnumItem("KEYED", "Keyed",
                 "Follow the rotation Blender plays between the keys in every rotation mode "
                 "(quaternion keys of opposite signs turn the long way)"),
        EnumItem("SHORTEST", "Shortest",
                 "Always the short way between consecutive keys (a keyed spin is not kept)"),
    ), flag="--rotation-path",
           help="rotation between keys: auto (quaternion keys are poses, Euler and "
                "axis-angle spins are kept), keyed (as Blender plays them), shortest"),
    # -- what is refined and what is written (holds, shared actions, frame range)
    Option("keep_holds", "bool", True, "Keep Holds",
           "Two or more consecutive keys with the same pose stay exactly still; the motion "
           "on either side is refined up to them",
           flag="--no-keep-holds", help="refine through holds (a hold may drift)",
           operations=_REFINE_ONLY),
    Option("single_user", "bool", False, "Single User",
           "When another object uses the same action (and slot), first give each selected "
           "item its own copy of the action. Off: such items are refused",
           flag="--single-user",
           help="give items whose action is shared their own copy first",
           affects_preview=False),
    Option("frame_range", "enum", "ALL", "Frame Range", items=(
        EnumItem("ALL", "All Keys", "Refine every key"),
        EnumItem("SELECTED_KEYS", "Selected Keys",
                 "Refine the span of the selected keys of each item's transform F-curves"),
        EnumItem("PREVIEW", "Preview Range", "Refine the keys inside the scene's preview range"),
        EnumItem("CUSTOM", "Custom", "Refine the keys from Start to End"),
    ), flag="--frame-range",
           help="keys to refine: all, selected_keys, preview (range), custom (start, end); "
                "keys outside stay as they are",
           operations=_REFINE_ONLY),
    Option("frame_start", "int", 1, "Start", "First frame of the custom frame range",
           min=-MAX_FRAME, max=MAX_FRAME, flag="--frame-start",
           shown_when=("frame_range", "CUSTOM"),
           help="first frame of --frame-range custom", operations=_REFINE_ONLY),
    Option("frame_end", "int", 250, "End", "Last frame of the custom frame range",
           min=-MAX_FRAME, max=MAX_FRAME, flag="--frame-end",
           shown_when=("frame_range", "CUSTOM"),
           help="last frame of --frame-range custom", operations=_REFINE_ONLY),
    # -------------------------------------------------- playback between the written keys
    Option("interpolation", "enum", "LINEAR", "Interpolation", items=(
        EnumItem("LINEAR", "Linear",
                 "Linear between the written keys: continuous, with a corner at every key"),
        EnumItem("BEZIER", "Bezier",
                 "Bezier keys whose handles follow the refined motion's tangent: smooth "
                 "(C1) across keys and close to the refined motion between them"),
    ), flag="--interpolation",
           help="how the written keys play between them: linear, or bezier with handles on "
                "the refined motion's tangent",
           affects_preview=False, operations=_REFINE_ONLY),
    # ------------------------------------------- fitting control poses to dense keys
    Option("fit_distance", "float", 1.0, "Distance Tolerance (mm)",
           "Largest distance between the dense keys and the refined motion in the scene, in "
           "millimetres (Unit Scale: 1 mm is 0.001 / Unit Scale Blender units; under a "
           "scaled parent, divided by its scale on the item's channels)",
           min=1e-4, max=1e6, soft_max=1000.0, step=10, precision=3,
           flag="--fit-distance",
           help="distance tolerance in millimetres in the scene (at its unit scale)",
           affects_preview=False, operations=_FIT_ONLY),
    Option("fit_angle", "float", 0.5, "Angle Tolerance (degrees)",
           "Largest rotation between the dense keys and the refined motion, in degrees",
           min=1e-4, max=180.0, soft_max=10.0, step=10, precision=3, flag="--fit-angle",
           help="rotation tolerance in degrees", affects_preview=False,
           operations=_FIT_ONLY),
    Option("fit_above_noise", "bool", True, "Above the Noise",
           "Count the tolerances from the noise of the dense keys (the jitter of a capture or "
           "a tracker): a key may be off by the tolerance plus the distance its noise alone "
           "reaches, so that the fit follows the motion, not the noise. Clean keys (a "
           "simulation's) have no noise to add",
           flag="--no-fit-above-noise",
           help="hold every dense key within the tolerances themselves, noise or not (a "
                "noisy capture then takes about a control pose per key)",
           affects_preview=False, operations=_FIT_ONLY),
    Option("fit_channels_alone", "bool", False, "Channels Alone",
           "Hold the tolerances on each item's own channels only. Off (the default), a bone "
           "or an object fitted with its parents is fitted, parents first, to its dense "
           "pose under their fitted motion, and its head, its tail and its orientation are "
           "held within the tolerances in the armature (the parent's space for objects); "
           "on, its parents' errors add to its own there",
           flag="--fit-channels-alone",
           help="hold the tolerances on each item's own channels only (a bone then moves "
                "by its parents' errors too in the armature)",
           affects_preview=False, operations=_FIT_ONLY),
    Option("fit_count", "int", 0, "Control Poses",
           "Number of control poses, those past the ends included (0: the fewest that meet "
           "the tolerances)",
           min=0, max=100000, soft_max=500, flag="--fit-count",
           help="number of control poses (0: the fewest within the tolerances)",
           affects_preview=False, operations=_FIT_ONLY),
    Option("fit_impacts", "bool", True, "Split at Impacts",
           "Split the motion where its velocity jumps (a bounce, a contact) and fit each "
           "piece on its own, the split pose shared",
           flag="--no-fit-impacts", help="never split the motion at velocity jumps",
           affects_preview=False, operations=_FIT_ONLY),
    Option("fit_impact_threshold", "float", 0.5, "Impact Threshold",
           "A velocity jump beyond this many times the motion's RMS speed (above its local "
           "trend) is an impact",
           min=0.01, max=100.0, soft_max=5.0, step=10, precision=2,
           flag="--fit-impact-threshold",
           help="velocity jump, in RMS speeds, that counts as an impact",
           affects_preview=False, operations=_FIT_ONLY, shown_when=("fit_impacts", True)),
    Option("fit_overhang", "bool", True, "Past the Ends",
           "Fit free control poses before the first and after the last dense key (one, two "
           "for B-splines of degree 4 and up), and play the refined motion between those "
           "keys only: the end rule no longer bends the motion near its ends, so a smooth "
           "motion takes far fewer control poses (B-splines most)",
           flag="--no-fit-overhang",
           help="keep every control pose within the dense keys' frames (the end rule then "
                "bends the motion near its ends)",
           affects_preview=False, operations=_FIT_ONLY),
)

#: Settings of the preview, held by the settings blocks only (not refine options).
PREVIEW_OPTIONS = (
    Option("preview_size", "float", 0.25, "Tripod Size",
           "Length of the axes of the preview tripods (scene units)",
           min=0.0001, soft_max=10.0, subtype="DISTANCE"),
    Option("preview_keys", "bool", True, "Show Keys",
           "Draw the original key poses as larger tripods in the preview"),
)

BY_NAME = {option.name: option for option in OPTIONS}

#: Option names kept working after a rename: ``{old name: (new name, old value -> new
#: value)}``. ``fit_in_armature`` (on: hold bones in the armature) is the opposite of
#: ``fit_channels_alone``, and holding in the armature is the default now.
DEPRECATED = {"fit_in_armature": ("fit_channels_alone", operator.not_)}


def undeprecate(values) -> dict:
    """``values`` (options by name) with deprecated names (:data:`DEPRECATED`) given as
    their new option. Raises :class:`OptionError` when both names are given with values
    that disagree."""
    out = dict(values)
    for old, (new, convert) in DEPRECATED.items():
        if old not in out:
            continue
        value = convert(bool(out.pop(old)))
        if new in out and bool(out[new]) != value:
            raise OptionError(old, f"deprecated alias of {new}; given both, and they "
                              "disagree")
        out[new] = value
    return out

#: The options with a default of their own for the fit, and the settings property holding
#: the fit's value of each (the option's own name holds the Refine Keys value).
FIT_SETTINGS = {option.name: f"fit_{option.name}" for option in OPTIONS
                if option.fit_default is not None}


def operation_defaults(operation: str, given) -> dict:
    """The values of ``operation``'s own defaults (:attr:`Option.fit_default`) for those
    options that ``given`` (names -> values) leaves out. An option shown for some schemes
    only keeps its ``default`` with another scheme (a fit with a B-spline scheme and no end
    rule given reflects its ends: extrapolation is the interpolatory schemes')."""
    scheme = str(given.get("scheme", BY_NAME["scheme"].default_for(operation))).upper()
    out = {}
    for name in FIT_SETTINGS:
        if name in given:
            continue
        option = BY_NAME[name]
        shown_for = option.scheme_values()
        out[name] = (option.default if shown_for and scheme not in shown_for
                     else option.default_for(operation))
    return out



# ------------------------------------------------------------- the error of a bad option
class OptionError(ValueError):
    """A refine option with an unknown name or a bad value; ``name`` is the option's name
    and ``message`` what is wrong with it. ``schemes``: for an option that does not apply
    to the scheme, the scheme identifiers it applies to (else empty), so that a surface
    with spellings of its own (the batch command's flags) can say it its way."""

    def __init__(self, name: str, message: str, schemes: tuple[str, ...] = ()):
        super().__init__(f"option {name!r}: {message}")
        self.name = name
        self.message = message
        self.schemes = schemes
