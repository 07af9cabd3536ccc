"""Tiny URDF documents built in code, for tests with closed-form answers."""

from __future__ import annotations

TINY_INERTIA = 'ixx="1e-9" ixy="0" ixz="0" iyy="1e-9" iyz="0" izz="1e-9"'


def _link(name: str, mass: float | None = None, com: str = "0 0 0", inertia: str = TINY_INERTIA) -> str:
    if mass is None:
        return f'<link name="{name}"/>'
    return (
        f'<link name="{name}"><inertial><origin xyz="{com}"/><mass value="{mass}"/>'
        f"<inertia {inertia}/></inertial></link>"
    )


def prismatic_point_mass(mass_kg: float, axis: str = "1 0 0") -> str:
    """A massless root with one prismatic joint carrying a point mass."""
    return (
        '<robot name="slider">'
        + _link("root")
        + _link("slider", mass_kg)
        + f'<joint name="slide" type="prismatic"><parent link="root"/><child link="slider"/>'
        f'<axis xyz="{axis}"/><limit lower="-1" upper="1" effort="100" velocity="1"/></joint>'
        "</robot>"
    )


def planar_two_link(l1_m: float, l2_m: float, m1_kg: float, m2_kg: float) -> str:
    """Two revolute joints about z; point masses at the ends of both links (in the xy plane)."""
    return (
        '<robot name="two_link">'
        + _link("root")
        + _link("link1", m1_kg, com=f"{l1_m} 0 0")
        + _link("link2", m2_kg, com=f"{l2_m} 0 0")
        + _link("tip")
        + '<joint name="j1" type="revolute"><parent link="root"/><child link="link1"/>'
        '<axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="2"/></joint>'
        f'<joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/>'
        f'<origin xyz="{l1_m} 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="2"/></joint>'
        f'<joint name="tip_fixed" type="fixed"><parent link="link2"/><child link="tip"/><origin xyz="{l2_m} 0 0"/></joint>'
        "</robot>"
    )


def box_base(mass_kg: float, izz: float) -> str:
    """A single rigid body (a mobile base) with a given mass and yaw inertia."""
    inertia = f'ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="{izz}"'
    return f'<robot name="base">{_link("base_link", mass_kg, inertia=inertia)}</robot>'


def pendulum(mass_kg: float, length_m: float) -> str:
    """A point mass hanging ``length_m`` below a revolute joint about the horizontal y axis."""
    return (
        '<robot name="pendulum">'
        + _link("root")
        + _link("bob", mass_kg, com=f"0 0 {-length_m}")
        + '<joint name="swing" type="revolute"><parent link="root"/><child link="bob"/>'
        '<axis xyz="0 1 0"/><limit lower="-3.2" upper="3.2" effort="100" velocity="5"/></joint>'
        "</robot>"
    )
