"""A pythonfmu FMU that raises inside do_step at a given time (for the master's failure tests)."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class FailingSource(Fmi2Slave):
    """Outputs y = t and raises once t reaches fail_time."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.fail_time = 0.05
        self.y = 0.0
        self.register_variable(Real("fail_time", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    start=0.05))
        self.register_variable(Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous))

    def do_step(self, current_time, step_size):
        if current_time + 1e-12 >= self.fail_time:
            raise RuntimeError(f"planned failure at t = {current_time}")
        self.y = current_time + step_size
        return True
