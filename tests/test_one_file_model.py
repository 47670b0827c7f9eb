"""Adding a model touches one file: a model written to a temporary file (a stylus tip
kept on a sphere, a shape no built-in has) is registered by ``import_models`` and then
synthesised, fitted, selected, given standard errors, drawn and put in a composite with
no other change.  Seeds 71-73 (never used to tune anything)."""

import textwrap

import numpy as np
import pytest

import cinfer_jax as cj
from cinfer_jax.inference.evaluation import geometry_errors
from cinfer_jax.models import import_models, unregister_model
from cinfer_jax.plotting import plot_fit
from cinfer_jax.synthetic import composite, generator

SPHERE = textwrap.dedent('''
    """Point-on-sphere: a point on the body stays on a sphere (a stylus tip on a ball). 5 DOF."""
    import jax.numpy as jnp
    import numpy as np

    from cinfer_jax.core import friction
    from cinfer_jax.core.geometry import rotation_matrix
    from cinfer_jax.models import CONTACT_BODY, CONTACT_GEOMETRY, Length, Param, Point, register_model, sampling as S


    def _sample(rng, t, cfg):
        """The tip wanders over a ball of radius 8-15 cm; the stylus tilts freely."""
        center, radius = S.random_centre(rng), rng.uniform(0.08, 0.15)
        u0 = S.random_unit(rng)
        wander = S.smooth_signal(rng, t, 3, 0.8)
        direction = u0 + wander - wander[:1]
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        contact_body = S.random_unit(rng) * rng.uniform(0.08, 0.18)
        quat = S.free_orientation(rng, t, S.random_quat(rng), cfg.rotation_scale)
        position = S.body_origin(center + radius * direction, quat, contact_body)
        return position, quat, {"contact_body": contact_body, "center": center, "radius": np.asarray(radius)}


    @register_model(
        "point_on_sphere",
        params={"contact_body": CONTACT_BODY, "center": Param((3,), init="position"),
                "radius": Param((), init="length")},
        friction=friction.point_contact("contact_body"),
        geometry={"center": Point(), "radius": Length(), **CONTACT_GEOMETRY},
        sampler=_sample,
    )
    def point_on_sphere(r, q, alpha):
        """Point-on-sphere: |r + A(q) s_bar - c| - radius."""
        gap = r + rotation_matrix(q) @ alpha["contact_body"] - alpha["center"]
        return jnp.sqrt(gap @ gap + 1e-12)[None] - alpha["radius"]
''')


@pytest.fixture(scope="module")
def sphere(tmp_path_factory):
    path = tmp_path_factory.mktemp("user_models") / "point_on_sphere.py"
    path.write_text(SPHERE)
    assert import_models([str(path)]) == ["point_on_sphere"]
    yield "point_on_sphere"
    unregister_model("point_on_sphere")


@pytest.fixture(scope="module")
def recording(sphere):
    return generator.generate(sphere, seed=71, config=generator.SyntheticConfig(duration=6.0))


def test_the_new_model_is_synthesised_and_fitted(sphere, recording):
    demo, truth = recording
    assert sphere in cj.list_models() and not cj.get_model(sphere).default_candidate
    result = cj.fit(demo, sphere, "wrench", restarts=8)
    errors = geometry_errors(truth.geometry, result.geometry, sphere)
    assert errors["center"] < 5e-3 and errors["radius"] < 3e-3 and errors["contact_point_body"] < 5e-3, errors
    assert not result.poor
    # its standard errors, named by the geometry types the file declared
    se = result.uncertainty
    assert {"center_mm", "radius_mm", "contact_point_body_mm"} <= set(se)
    assert all(np.isfinite(se[k]) and 0.0 < se[k] < 10.0 for k in ("center_mm", "radius_mm")), se
    assert not se["unidentified"]


@pytest.mark.slow(expected_s=29)
def test_the_new_model_is_selected_against_the_paper_models(sphere, recording):
    demo, _ = recording
    selection = cj.select(demo, [sphere, "point_on_plane", "planar"])
    assert selection.model == sphere and selection.explained


def test_the_new_model_is_drawn(sphere, recording, tmp_path):
    demo, _ = recording
    result = cj.fit(demo, sphere, "wrench", restarts=8)
    path = plot_fit(demo, result, tmp_path / "sphere.png")
    assert path.exists() and path.stat().st_size > 10_000


@pytest.mark.slow(expected_s=47)
def test_the_new_model_is_found_in_a_composite(sphere):
    demo, spans = composite.composite([(sphere, 4.0), ("carry", 1.5), ("prismatic_relaxed", 3.0)], seed=73)
    assert [s.model for s in spans if s.kind == "constraint"] == [sphere, "prismatic_relaxed"]
    inference = cj.infer(demo, [sphere, "prismatic_relaxed", "point_on_plane"])
    found = [(s.model, s.start_index, s.end_index) for s in inference.segments]
    truth = next(s for s in spans if s.model == sphere)
    kept = [f for f in found if f[0] == sphere]
    assert kept, found
    overlap = max(min(e, truth.end_index) - max(s, truth.start_index) for _, s, e in kept)
    assert overlap > 0.8 * (truth.end_index - truth.start_index), (found, truth)
