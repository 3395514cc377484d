"""A small foreign pythonfmu FMU (no railcosim code, no ``source_guid``) for the faulty-FMU tests: y = gain * u."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class FaultyTestGain(Fmi2Slave):
    """y = gain * u, held over the step."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.gain, self.u, self.y = 2.0, 0.0, 0.0
        self.register_variable(Real("gain", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.y = self.gain * self.u
        return True
