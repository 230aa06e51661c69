"""Drop parameters: the payload-parachute system, as in the recordings' ``drop`` metadata."""
import math
from dataclasses import asdict, dataclass, fields
from typing import Dict, Mapping

#: name -> (unit, lower bound (exclusive), upper bound (inclusive), description)
PARAMETER_RANGES = {
    'payload_mass': ('kg', 0.0, 1.0e5, 'total suspended mass m'),
    'canopy_area': ('m^2', 0.0, 1.0e4, 'reference surface area S'),
    'canopy_diameter': ('m', 0.0, 1.0e3, 'characteristic diameter D'),
    'chute_air_volume': ('m^3', -1.0e-12, 1.0e5,
                         'air volume moving with the canopy v_chute (>= 0)'),
    'cd_steady': ('', 0.0, 10.0, 'steady-descent drag coefficient C_D^steady'),
    'air_density': ('kg/m^3', 0.0, 2.0, 'air density rho'),
}


@dataclass(frozen=True)
class DropParameters:
    """
    The constants of one drop (SI units).

    Attributes
    ----------
    payload_mass : float
        Total suspended mass m, kg (Eq. 17, 20).
    canopy_area : float
        Reference surface area S, m^2 (Eq. 1).
    canopy_diameter : float
        Characteristic diameter D, m (Eq. 6).
    chute_air_volume : float
        Air volume v_chute moving with the inflated canopy, m^3 (added mass rho v_chute, Eq. 20).
    cd_steady : float
        Steady-descent drag coefficient C_D^steady.
    air_density : float
        Air density rho, kg/m^3.

    """

    payload_mass: float
    canopy_area: float
    canopy_diameter: float
    chute_air_volume: float
    cd_steady: float
    air_density: float

    def __post_init__(self):
        for f in fields(self):
            check_parameter(f.name, getattr(self, f.name))

    @classmethod
    def from_mapping(cls, values: Mapping[str, object]) -> 'DropParameters':
        """
        Build from a mapping of names to numbers or decimal strings (MCAP ``drop`` metadata).

        Raises
        ------
        ValueError
            Naming the first missing or non-physical parameter and its allowed range.

        """
        missing = [f.name for f in fields(cls) if f.name not in values]
        if missing:
            raise ValueError(f'missing drop parameter(s): {", ".join(missing)}')
        parsed = {}
        for f in fields(cls):
            try:
                parsed[f.name] = float(values[f.name])
            except (TypeError, ValueError):
                raise ValueError(f'{f.name}={values[f.name]!r} is not a number '
                                 f'(allowed {describe_range(f.name)})') from None
        return cls(**parsed)

    def to_metadata(self) -> Dict[str, str]:
        """Return the MCAP ``drop`` metadata record: names to decimal strings."""
        return {k: repr(float(v)) for k, v in asdict(self).items()}

    @property
    def weight(self) -> float:
        """Suspended weight W = m g, N."""
        return self.payload_mass * STANDARD_GRAVITY


#: standard gravity g, m/s^2
STANDARD_GRAVITY = 9.80665


def describe_range(name: str) -> str:
    """Human-readable allowed range of a drop parameter, e.g. ``0 < payload_mass <= 100000 kg``."""
    unit, low, high, _ = PARAMETER_RANGES[name]
    low_text = f'0 <= {name}' if low < 0 else f'{low:g} < {name}'
    return f'{low_text} <= {high:g} {unit}'.rstrip()


def check_parameter(name: str, value: float) -> float:
    """
    Return ``value`` if it is a finite number inside ``name``'s physical range.

    Raises
    ------
    ValueError
        ``"<name>=<value> is outside the allowed range <range>"``.

    """
    _, low, high, _ = PARAMETER_RANGES[name]
    if not isinstance(value, (int, float)) or not math.isfinite(value) or not low < value <= high:
        raise ValueError(f'{name}={value!r} is outside the allowed range {describe_range(name)}')
    return float(value)
