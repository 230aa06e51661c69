"""
The ``decel_drag: estimate`` diagnostic status: the estimate's values and its level and text.

Values are decimal strings (empty while unknown, never ``nan``), the estimate's 1-sigma standard
errors (``*_std``, the values' units) beside its values; the level is the worst of the
re-arm note, the estimate's validity checks, every riser cell dead and a withheld or degraded
estimate; the message names each, worst first, or says what the estimator waits for.
"""
from typing import Mapping, Optional, Tuple

from ..events import ERROR, OK, WARN, DiagnosticStatus, Estimate

#: name of the estimate status in ``/diagnostics``
ESTIMATE_STATUS = 'decel_drag: estimate'


def _text(x, fmt='.6g') -> str:
    return '' if x is None else format(x, fmt)      # unknown yet: empty, never 'nan'


def estimate_status(estimate: Estimate, *, airspeed_lag: Optional[float],
                    load_scale: Optional[float], refined_stamp: Optional[float], rearms: int,
                    resets: int, drops: int, rearm_note: Optional[Tuple[int, str]],
                    check_messages: Mapping[str, str], every_cell_dead: bool,
                    drag_law_known: bool, withheld: str) -> DiagnosticStatus:
    """
    Return the ``decel_drag: estimate`` status of ``estimate`` (its phase set).

    Parameters
    ----------
    estimate : Estimate
        The drop's estimate.
    airspeed_lag, load_scale : float or None
        The fused speed's sensor lag (s) and load scale.
    refined_stamp : float or None
        Input time of the drag-law refinement, s.
    rearms, resets, drops : int
        Re-arms, resets and drops (line stretch seen) so far.
    rearm_note : (int, str) or None
        Level and text of the last re-arm, until the next line stretch.
    check_messages : mapping
        Validity check name -> its message (the name itself when missing).
    every_cell_dead : bool
        Riser cells are known and none measures.
    drag_law_known : bool
        A drag law is published (the drag and forecasts come from it).
    withheld : str
        Why the estimate is withheld or degraded ('' = neither).

    """
    est = estimate
    values = {
        'phase': est.phase, 'c_init': _text(est.c_init), 'cd_steady': _text(est.cd_steady),
        'beta': _text(est.beta), 'v_i': _text(est.v_i), 'v_terminal': _text(est.v_terminal),
        'delta_i': _text(est.delta_i), 't_line_stretch': _text(est.t_line_stretch, '.6f'),
        't_inflation_end': _text(est.t_inflation_end, '.6f'),
        'estimate_stamp': _text(est.estimate_stamp, '.6f'),
        'b0': _text(est.b0), 'b1': _text(est.b1), 'fill_time': _text(est.fill_time),
        'c_init_std': _text(est.c_init_std), 'beta_std': _text(est.beta_std),
        'v_i_std': _text(est.v_i_std), 't_inflation_end_std': _text(est.t_inflation_end_std),
        'v_terminal_std': _text(est.v_terminal_std),
        'airspeed_lag': _text(airspeed_lag), 'load_scale': _text(load_scale),
        'refined_stamp': _text(refined_stamp, '.6f'),
        'rearms': str(rearms), 'resets': str(resets), 'drops': str(drops),
    }
    level = OK
    messages = []
    if rearm_note is not None:
        level = rearm_note[0]
        messages.append(rearm_note[1])
    for name, lvl in est.checks.items():
        values[f'check {name}'] = lvl
        if lvl != 'ok':
            level = max(level, WARN if lvl == 'warn' else ERROR)
            messages.append(check_messages.get(name, name))
    if every_cell_dead:
        level = max(level, WARN if drag_law_known else ERROR)
        messages.insert(0, 'no riser load measured (every cell dead): ' + (
            'drag and forecasts from the model at the fused speed' if drag_law_known
            else 'the end of inflation cannot be identified'))
    if withheld:      # degraded (an estimate exists) or withheld (none)
        level = max(level, WARN if est.c_init is not None else ERROR)
        messages.insert(0, f'estimate {"degraded" if est.c_init is not None else "withheld"}'
                        f': {withheld}')
    if not messages or messages == [rearm_note and rearm_note[1]]:
        messages.append({'waiting': 'waiting for line stretch',
                         'inflation': 'inflating: waiting for the end of inflation'}.get(
            est.phase, f'drag law: C_init={_text(est.c_init, ".4g")}, '
            f'beta={_text(est.beta, ".4g")}'))
    return DiagnosticStatus(ESTIMATE_STATUS, level, '; '.join(messages), values)
