"""Step schedules (heading steps, open-loop offsets): the value in force at a time."""


def schedule_value(schedule: tuple[tuple[float, float], ...], t_s: float, before: float) -> float:
    """Value of a step schedule [(t_s, value), ...] at t_s (``before`` until the first step)."""
    value = before
    for t_step, v in schedule:
        if t_s + 1e-9 >= t_step:
            value = v
        else:
            break
    return value
