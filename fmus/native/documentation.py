"""The documentation folder of the native FMUs: what a user of the FMU in another tool must know that
the model description cannot say, chiefly how the inputs vary over a step (docs/fmus.md, "Input
derivatives"). FMI 2.0 names ``documentation/_main.html`` its entry point, FMI 3.0
``documentation/index.html``."""

from __future__ import annotations

from html import escape

#: FMI 2.0, section 4.2.1, on fmi2SetRealInputDerivatives: the sentence the FMI 2 semantics follow.
FMI2_QUOTE = "Inputs and their derivatives are set with respect to the beginning of a communication time step."

_FMI2 = (
    "<p>This FMU declares <code>canInterpolateInputs=\"true\"</code>: <code>fmi2SetRealInputDerivatives</code> "
    "takes the first and second time derivatives (order 1 and 2) of every Real input, and the state is advanced "
    "exactly for the input <code>u(t + &tau;) = u + &tau; u' + &tau;<sup>2</sup>/2 u''</code> over the step.</p>"
    "<p>FMI 2.0 (section 4.2.1): &ldquo;{quote}&rdquo; So the value <code>u</code> and the derivatives set before "
    "<code>fmi2DoStep(t, h)</code> describe the input from <code>t</code> and belong to that step only:</p>"
    "<ul><li>after the step the derivatives are 0 again: a step without new derivatives holds each input at the "
    "value last set with <code>fmi2SetReal</code>, as an FMU that cannot interpolate does;</li>"
    "<li>the FMU never changes an input's value: <code>fmi2GetReal</code> of an input returns the value set, and "
    "the next step starts from it;</li>"
    "<li>the outputs read after the step are those at <code>t + h</code> of that step, computed with the input's "
    "value <code>u(t + h)</code> on its polynomial, until the input is set again.</li></ul>"
    "<p>An importer that interpolates sets the derivatives before every step. The FMU state (get, set, "
    "serialize) holds the inputs, their set values and the derivatives not yet used.</p>"
)

_FMI3 = (
    "<p>FMI 3.0 has no <code>SetRealInputDerivatives</code>. Every Float64 input <code>x</code> has companion "
    "inputs <code>x_rate</code> and <code>x_rate2</code> (0 by default: a held input), its first and second time "
    "derivatives over the next step; the state is advanced exactly for <code>x + &tau; x_rate + &tau;<sup>2</sup>/2 "
    "x_rate2</code>. Being input variables, the companions keep their values until set again, and the polynomial "
    "continues from step to step: after a step <code>x</code> and <code>x_rate</code> hold their values at its end "
    "(the convention of railcosim's pythonfmu FMUs).</p>"
)


def documentation_html(kind: str, fmi_version: int) -> str:
    """The documentation page of the native FMU ``kind`` for FMI ``fmi_version`` (2 or 3), as HTML text."""
    body = _FMI2.format(quote=escape(FMI2_QUOTE)) if fmi_version == 2 else _FMI3
    return (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{escape(kind)}</title></head>\n<body>"
            f"<h1>{escape(kind)} (railcosim, native, FMI {fmi_version}.0)</h1>\n<h2>Inputs over a step</h2>\n"
            f"{body}\n</body></html>\n")


def documentation_entry(fmi_version: int) -> str:
    """The path of the documentation's entry point in the FMU archive for FMI ``fmi_version``."""
    return "documentation/_main.html" if fmi_version == 2 else "documentation/index.html"
