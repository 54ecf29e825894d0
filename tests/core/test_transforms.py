import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from backend.core import transforms as tf

vec3 = arrays(np.float64, 3, elements=st.floats(-3.0, 3.0))


@given(vec3, vec3)
@settings(max_examples=200, deadline=None)
def test_invert_T_is_inverse(w: np.ndarray, p: np.ndarray) -> None:
    T = tf.make_T(tf.so3_exp(w), p)
    assert np.allclose(tf.invert_T(T) @ T, np.eye(4), atol=1e-12)


@given(vec3)
@settings(max_examples=300, deadline=None)
def test_so3_log_exp_roundtrip(w: np.ndarray) -> None:
    R = tf.so3_exp(w)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.allclose(tf.so3_exp(tf.so3_log(R)), R, atol=1e-8)
    assert np.linalg.norm(tf.so3_log(R)) <= np.pi + 1e-9


def test_so3_log_near_pi() -> None:
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    for angle in (np.pi - 1e-7, np.pi):
        R = tf.so3_exp(axis * angle)
        w = tf.so3_log(R)
        assert np.isclose(np.linalg.norm(w), angle, atol=1e-6)
        assert np.allclose(tf.so3_exp(w), R, atol=1e-9)


@given(vec3)
@settings(max_examples=200, deadline=None)
def test_quaternion_roundtrip_wxyz(w: np.ndarray) -> None:
    R = tf.so3_exp(w)
    q = tf.quat_wxyz_from_matrix(R)
    assert q[0] >= 0 and np.isclose(np.linalg.norm(q), 1.0)
    assert np.allclose(tf.matrix_from_quat_wxyz(q), R, atol=1e-8)


def test_quaternion_convention_is_wxyz() -> None:
    q = tf.quat_wxyz_from_matrix(tf.so3_exp([0.0, 0.0, np.pi / 2]))
    assert np.allclose(q, [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])


@given(arrays(np.float64, 3, elements=st.floats(-3.0, 3.0)))
@settings(max_examples=200, deadline=None)
def test_rpy_roundtrip(rpy: np.ndarray) -> None:
    R = tf.rpy_to_matrix(rpy)
    assert np.allclose(tf.rpy_to_matrix(tf.matrix_to_rpy(R)), R, atol=1e-9)


def test_transform_points_and_look_at() -> None:
    T = tf.look_at([1.0, 0.0, 0.5], [1.0, 2.0, 0.5])
    assert np.allclose(T[:3, 2], [0.0, 1.0, 0.0])  # optical z toward the target
    assert np.allclose(T[:3, 1], [0.0, 0.0, -1.0])  # image y points down
    p_cam = np.array([[0.0, 0.0, 2.0]])
    assert np.allclose(tf.transform_points(T, p_cam), [[1.0, 2.0, 0.5]])
