"""The fem/ modules split for issue 24 (model, sections, sections3d, joints): every name stays importable
from its old module, the planar and spatial sections share one set of parameter checks, the planar and
spatial models one design mixin, and models still pickle."""
import importlib
import logging
import pickle

import pytest

from casmbs.errors import InputError
from casmbs.fem import model, model3d, sections, sections3d
from casmbs.fem.model_design import ModelDesign
from casmbs.fem.section_checks import ParametricSection

#: the casmbs names each module exported before the split (read from its namespace at f15470f)
NAMES = {
    "casmbs.fem.model": "Beam COMPONENTS Constraint ContinuumBody DesignVariable Distance FFRBody GroundPin "
                        "InputError JOINT_TYPES Joint Model Node PointMass PrescribedRelativeRotation "
                        "PrescribedRotation PrescribedTranslation Prismatic Revolute RigidBody TubeSection UNITS "
                        "Weld constraint_rows redundant_rows validate_design",
    "casmbs.fem.sections": "ALUMINIUM HollowRectangle HollowTube InputError Material STEEL SolidCircle "
                           "SolidRectangle TubeSection USER_OUTPUTS UserSection tube_shear_factor "
                           "tube_shear_stress_factor",
    "casmbs.fem.sections3d": "ALUMINIUM Box Circle InputError Material N_SERIES PROP_NAMES Rectangle SECTION_PROPS "
                             "Tube USER_OUTPUTS UserSection3D cowper_box element_props point_stresses "
                             "rectangle_side_shear rectangle_torsion_constant tube_shear_factor",
    "casmbs.fem.joints": "Distance GroundPin InputError JOINT_TYPES Joint PrescribedRelativeRotation "
                         "PrescribedRotation PrescribedTranslation Prismatic RANK_TOL Revolute Weld check_function "
                         "constraint_rows redundant_rows row_names",
}


@pytest.mark.parametrize("module", sorted(NAMES))
def test_every_name_stays_importable_from_its_old_module(module):
    mod = importlib.import_module(module)
    missing = [n for n in NAMES[module].split() if not hasattr(mod, n)]
    assert not missing, f"{module} lost {missing}"


def test_the_planar_and_spatial_sections_share_one_set_of_checks():
    for planar, spatial in ((sections.HollowTube, sections3d.Tube), (sections.HollowRectangle, sections3d.Box)):
        assert issubclass(planar, ParametricSection) and issubclass(spatial, ParametricSection)
        assert planar.check_bounds is spatial.check_bounds and planar.check_values is spatial.check_values


@pytest.mark.parametrize("section, where, text", [
    (sections.HollowTube(), "beam 'b'", "beam 'b' (HollowTube): the bounds admit no valid section: at the most "
                                        "favourable corner d = 0.02 m, t = 0.011 m, wall thickness t = 0.011 m must be < d/2"),
    (sections3d.Tube(), "beam 'b'", "beam 'b' (Tube): the bounds admit no valid section: at the most "
                                    "favourable corner d = 0.02 m, t = 0.011 m, wall thickness t = 0.011 m must be < d/2"),
])
def test_a_box_without_a_valid_section_is_refused_at_its_best_corner(section, where, text):
    with pytest.raises(InputError) as err:
        section.check_bounds({"d": 0.01, "t": 0.011}, {"d": 0.02, "t": 0.02}, where)
    assert str(err.value).startswith(text), str(err.value)


@pytest.mark.parametrize("section", [sections.HollowTube(), sections3d.Tube()])
def test_a_box_holding_invalid_sections_too_is_logged(section, caplog):
    with caplog.at_level(logging.WARNING, logger="casmbs.fem"):
        section.check_bounds({"d": 0.01, "t": 0.001}, {"d": 0.05, "t": 0.008}, "beam 'b'")
    assert "the design bounds also hold invalid sections (at d = 0.01 m, t = 0.008 m" in caplog.text


def test_the_positivity_messages_keep_each_familys_wording():
    with pytest.raises(InputError, match=r"^beam 'b' \(HollowTube\): lower bound of wall thickness must be > 0 m, "
                                         r"got -0.001$"):
        sections.HollowTube().check_bounds({"d": 0.01, "t": -0.001}, {"d": 0.05, "t": 0.008}, "beam 'b'")
    with pytest.raises(InputError, match=r"^beam 'b' \(Tube\): lower bound of wall thickness t must be > 0 m, "
                                         r"got -0.001$"):
        sections3d.Tube().check_bounds({"d": 0.01, "t": -0.001}, {"d": 0.05, "t": 0.008}, "beam 'b'")


def test_the_planar_and_spatial_models_share_the_design_mixin():
    assert issubclass(model.Model, ModelDesign) and issubclass(model3d.SpatialModel, ModelDesign)
    m = model3d.SpatialModel()
    m.add_design_variable("d1")
    with pytest.raises(InputError, match="design 'd1': value must be > 0 m, got -1.0"):
        m.check_design([-1.0])


def test_a_model_pickles_and_the_old_class_paths_resolve():
    m = model.Model()
    m.add_design_variable("d1", 0.01, 0.1, 0.05, "m")
    m.add_node("a", 0.0, 0.0)
    m.add_node("b", 1.0, 0.0)
    m.add_beam("e1", "a", "b", sections.HollowTube(d="d1", t=0.003))
    m.pin_ground("a")
    m.validate()
    back = pickle.loads(pickle.dumps(m))
    assert back == m and back.design_variables == m.design_variables
    # a pickle written before the split names these classes by their old modules (the GLOBAL opcode)
    for old, new, name in (("casmbs.fem.model", "casmbs.fem.model_design", "DesignVariable"),
                           ("casmbs.fem.sections", "casmbs.fem.sections_user", "UserSection"),
                           ("casmbs.fem.sections3d", "casmbs.fem.sections3d_user", "UserSection3D"),
                           ("casmbs.fem.joints", "casmbs.fem.joints_drives", "PrescribedRotation"),
                           ("casmbs.fem.joints", "casmbs.fem.joints_base", "Joint")):
        cls = getattr(importlib.import_module(new), name)
        assert cls.__module__ == new
        assert pickle.loads(f"c{old}\n{name}\n.".encode()) is cls
