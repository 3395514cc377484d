"""Modal bodies: Table 1 roots, orthonormality, free-free boundary conditions, rigid modes, files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from railcosim import physics
from railcosim.physics import BeamBody, ParameterError, RigidBody, SuspensionUnit, Vehicle

TABLE1_ALPHA = (4.7300, 7.8532, 10.9956, 14.1371, 17.2787)  # paper's Table 1, n = 3..7


def test_roots_reproduce_table1_to_four_decimals() -> None:
    alpha = physics.beam_elastic_alpha(5)
    # Table 1 truncates (14.137165 is printed 14.1371, 17.278760 as 17.2787), so compare the
    # truncated values exactly rather than rounded ones.
    assert (np.floor(alpha * 1e4) / 1e4).round(4).tolist() == list(TABLE1_ALPHA)
    assert np.all(np.abs(alpha - TABLE1_ALPHA) < 1e-4)
    assert physics.beam_root(1) == pytest.approx(2.36502, abs=5e-6)  # PHYSICS.md erratum 3


def test_roots_solve_eq_4_3() -> None:
    for j in range(1, 12):
        mu = physics.beam_root(j)
        residual = math.tan(mu) + math.tanh(mu) if j % 2 else math.tan(mu) - math.tanh(mu)
        assert abs(residual) < 1e-9 * (1 + math.tan(mu) ** 2)


def _gauss(length: float, n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    nodes, weights = np.polynomial.legendre.leggauss(n)
    return 0.5 * length * nodes, 0.5 * length * weights


def test_beam_modes_are_orthonormal_to_l_over_4() -> None:
    length, n_modes = 22.0, 10
    x, w = _gauss(length)
    phi = physics.beam_mode_shapes(n_modes, x, length)
    gram = phi.T @ (w[:, None] * phi)
    assert np.max(np.abs(gram - length / 4 * np.eye(n_modes))) < 1e-10 * length


def test_elastic_modes_satisfy_free_free_beam_equations() -> None:
    """phi'''' = (2 mu / L)^4 phi inside, phi'' = phi''' = 0 at both ends (independent of Eq. 4-2's form)."""
    length = 22.0
    for mode in (3, 4, 5, 6):
        mu = physics.beam_root(mode - 2)
        beta = 2 * mu / length
        step = 1e-2
        x = np.linspace(-length / 2 + 3 * step, length / 2 - 3 * step, 9)
        f = lambda s: physics.beam_mode_shape(mode, s, length)  # noqa: E731
        fourth = (f(x + 2 * step) - 4 * f(x + step) + 6 * f(x) - 4 * f(x - step) + f(x - 2 * step)) / step**4
        assert np.allclose(fourth, beta**4 * f(x), rtol=1e-3, atol=1e-3 * beta**4)
        for end in (-length / 2, length / 2):
            inward = -1 if end > 0 else 1
            pts = end + inward * step * np.arange(5)
            values = f(pts)
            # one-sided second and third derivatives at the end (second-order accurate)
            second = (2 * values[0] - 5 * values[1] + 4 * values[2] - values[3]) / step**2
            third = inward * (-2.5 * values[0] + 9 * values[1] - 12 * values[2] + 7 * values[3] - 1.5 * values[4]) / step**3
            assert abs(second) < 2e-3 * beta**2 and abs(third) < 2e-2 * beta**3


def test_beam_modal_data_and_paper_load_vector() -> None:
    vehicle = Vehicle(body=BeamBody(elastic_modes=4), units=(SuspensionUnit(x=9.3), SuspensionUnit(x=-9.3)))
    modal = vehicle.modal
    length, a = 22.0, 9.3
    assert np.allclose(modal.modal_masses, 19000.0 / 4)
    assert np.allclose(modal.unit_mode_values[:, :2], [[0.5, math.sqrt(3) * a / length],
                                                       [0.5, -math.sqrt(3) * a / length]], rtol=1e-15, atol=0)
    # Eq. 4-7 / erratum 8: F = beta [L/4, sqrt(3) L/12]; the linear load does not excite elastic modes
    assert modal.aero_load_shape[:2] == pytest.approx([length / 4, math.sqrt(3) * length / 12], rel=1e-13)
    assert np.max(np.abs(modal.aero_load_shape[2:])) < 1e-11
    assert modal.angular_frequencies[2] / (2 * math.pi) == pytest.approx(8.43, rel=1e-12)
    alpha = physics.beam_elastic_alpha(4)
    assert modal.angular_frequencies[2:] / modal.angular_frequencies[2] == pytest.approx((alpha / alpha[0]) ** 2)


def test_given_bending_stiffness_sets_frequencies() -> None:
    body = BeamBody(elastic_modes=1, bending_stiffness=2.0e9)
    omega = Vehicle(body=body).modal.angular_frequencies[2]
    assert omega**2 == pytest.approx(2.0e9 * physics.beam_elastic_alpha(1)[0] ** 4 / (19000.0 * 22.0**3))


def test_rigid_body_modes_are_mass_normalised() -> None:
    body = RigidBody(mass=19000.0, length=22.0, width=3.0)
    vehicle = physics.four_unit_vehicle()
    modal = vehicle.modal
    pitch, roll = body.inertias
    assert pitch == pytest.approx(19000.0 * 22.0**2 / 12) and roll == pytest.approx(19000.0 * 9.0 / 12)
    assert np.allclose(modal.modal_masses, 1.0) and np.allclose(modal.angular_frequencies, 0.0)
    # a rigid displacement field w(x, y) = z + theta x + psi y maps to q = [sqrt(M) z, sqrt(J_p) theta, sqrt(J_r) psi]
    z, theta, psi = 0.01, 2e-3, -3e-3
    q = np.array([math.sqrt(19000.0) * z, math.sqrt(pitch) * theta, math.sqrt(roll) * psi])
    expected = [z + theta * u.x + psi * u.y for u in vehicle.units]
    assert modal.unit_mode_values @ q == pytest.approx(expected, rel=1e-13)
    # kinetic energy of the rigid motion: 1/2 q'^T q' = 1/2 (M z'^2 + J_p theta'^2 + J_r psi'^2)
    assert 0.5 * q @ q == pytest.approx(0.5 * (19000.0 * z**2 + pitch * theta**2 + roll * psi**2))


def test_modal_file_round_trip(tmp_path) -> None:
    reference = physics.paper_example().modal
    modes = [{"name": name, "frequency_hz": 0.0, "modal_mass": float(mass), "unit_values": values.tolist(),
              "aero_load": float(load)}
             for name, mass, values, load in zip(reference.mode_names, reference.modal_masses,
                                                 reference.unit_mode_values.T, reference.aero_load_shape)]
    path = tmp_path / "modes.json"
    path.write_text(json.dumps({"description": "beam rigid modes", "modes": modes}))
    vehicle = Vehicle(body=physics.FileModalBody(path=str(path)), units=physics.paper_example().units)
    assert np.array_equal(vehicle.modal.unit_mode_values, reference.unit_mode_values)
    assert np.array_equal(vehicle.modal.aero_load_shape, reference.aero_load_shape)
    harmonic_file = physics.solve_harmonic(vehicle, physics.Excitation.case_aero(), "full")
    harmonic_beam = physics.solve_harmonic(physics.paper_example(), physics.Excitation.case_aero(), "full")
    assert np.allclose(harmonic_file.coordinates, harmonic_beam.coordinates, rtol=1e-13, atol=0)


@pytest.mark.parametrize("content, message", [
    ("not json", "is not valid JSON"),
    (json.dumps({"modes": []}), "non-empty list"),
    (json.dumps({"modes": [{"frequency_hz": 0, "modal_mass": -1, "unit_values": [1, 1]}]}), r"modes\[0\]\.modal_mass = -1"),
    (json.dumps({"modes": [{"frequency_hz": 0, "modal_mass": 1, "unit_values": [1]}]}), "list of 2 numbers"),
    (json.dumps({"modes": [{"frequency_hz": 0, "modal_mass": 1}]}), r"unit_values = None: is required"),
    (json.dumps({"modes": [{"frequency_hz": 0, "modal_mass": 1, "unit_values": [1, 1], "damping": 2}]}), "damping"),
])
def test_broken_modal_files(tmp_path, content: str, message: str) -> None:
    path = tmp_path / "modes.json"
    path.write_text(content)
    with pytest.raises(ParameterError, match=message):
        Vehicle(body=physics.FileModalBody(path=str(path)), units=physics.paper_example().units)


def test_missing_modal_file() -> None:
    with pytest.raises(ParameterError, match="cannot be read"):
        Vehicle(body=physics.FileModalBody(path="/nonexistent/modes.json"), units=physics.paper_example().units)
