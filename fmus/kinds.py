"""What each kind of FMU is (docs/fmus/README.md §2): one profile per kind of ``plant_model.conventions.FMU_KINDS``.

A profile says which FMI version a kind speaks, which glue and which FMI headers its
sources carry, which platforms it compiles for (binary folder per compiler), which
model-description writer it uses and whether a build fixes parameters at generation
(``--set``). The Python kind is pythonfmu's build with our binary (:mod:`.build`); the
C kinds share one staging-and-compile path (:mod:`.native`).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..plant_model.conventions import FMU_KINDS

__all__ = ["Kind", "KINDS", "C_KINDS", "FMI2_KINDS", "kind", "BUILD_CHOICES"]


@dataclass(frozen=True)
class Kind:
    """One kind of FMU."""

    name: str
    fmi_version: str  # "2.0" or "3.0"
    folder: str  # sub-folder of the FMU folder
    compiled: bool  # its binaries are our C sources compiled (native, fmi3), not the Python bootstrap
    glue: tuple[str, ...] = ()  # fmus/c files of its FMI glue (the unity source ends with the .c ones)
    fmi_headers: tuple[str, ...] = ()  # the standard's headers its sources need (from the pinned fmpy)
    platforms: tuple[tuple[str, str], ...] = ()  # (compiler: "gcc" or "mingw", binaries/ sub-folder)
    token_attribute: str = "guid"  # the model description's attribute holding the content GUID
    fixes_at_generation: bool = False  # what the interface cannot change at run time is fixed by --set
    generation_tool: str = ""

    @property
    def fmi_prefix(self) -> str:
        """``fmi2`` or ``fmi3``: the prefix of the standard's names in this kind."""
        return "fmi" + self.fmi_version[0]


FMI2_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
FMI3_HEADERS = ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")

_PROFILES = (
    Kind("python", "2.0", FMU_KINDS["python"], False, generation_tool="(Python, pythonfmu)"),
    Kind(
        "native",
        "2.0",
        FMU_KINDS["native"],
        True,
        glue=("s6d_fmi2_names.h", "s6d_fmi2.c"),
        fmi_headers=FMI2_HEADERS,
        platforms=(("gcc", "linux64"), ("mingw", "win64")),
        fixes_at_generation=True,
        generation_tool="(native C)",
    ),
    Kind(
        "fmi3",
        "3.0",
        FMU_KINDS["fmi3"],
        True,
        glue=("s6d_fmi3_map.h", "s6d_fmi3.c"),
        fmi_headers=FMI3_HEADERS,
        platforms=(("gcc", "x86_64-linux"), ("mingw", "x86_64-windows")),
        token_attribute="instantiationToken",
        fixes_at_generation=True,
        generation_tool="(native C, FMI 3.0)",
    ),
)
KINDS: dict[str, Kind] = {k.name: k for k in _PROFILES}
if tuple(KINDS) != tuple(FMU_KINDS):  # the one list of kinds is conventions.FMU_KINDS
    raise AssertionError(f"fmus.kinds profiles {tuple(KINDS)} differ from FMU_KINDS {tuple(FMU_KINDS)}")
C_KINDS = tuple(k.name for k in _PROFILES if k.compiled)
FMI2_KINDS = tuple(k.name for k in _PROFILES if k.fmi_version == "2.0")
BUILD_CHOICES = ("all", *KINDS)


def kind(name: str) -> Kind:
    """The profile of kind ``name``; ValueError naming it when there is none."""
    if name not in KINDS:
        raise ValueError(f"FMU kind {name!r} is not one of {', '.join(KINDS)}")
    return KINDS[name]
