"""Task tables (paper Table 1), task-spec parsing and task validation."""

import numpy as np
import pytest

from sb3_cpesfa.tasks import TASK_TABLES, parse_task_spec, task_table, tasks_from_spec, validate_task

# ---------------------------------------------------------------------------------------------------
# Task tables
# ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("family", ["reacher", "objects"])
def test_task_table_shape_and_dtype(family):
    table = task_table(family)
    assert table.shape == (9, 4)
    assert table.dtype == np.float64
    np.testing.assert_array_equal(table, np.array(TASK_TABLES[family]))


@pytest.mark.parametrize(
    ("task_id", "weights"),
    [
        (1, [1, 0, 0, 0]),
        (4, [0, 0, 0, 1]),
        (5, [0.25, 0.25, 0.25, 0.25]),
        (6, [-0.25, 0.25, 0.25, 0.25]),
        (9, [0.25, 0.25, 0.25, -0.25]),
    ],
)
def test_reacher_table_rows(task_id, weights):
    np.testing.assert_array_equal(task_table("reacher")[task_id - 1], weights)


@pytest.mark.parametrize(
    ("task_id", "weights"),
    [
        (1, [1, 0, 0, 10]),
        (3, [1, 0, 1, 10]),
        (5, [-1, 1, 1, 10]),
        (8, [1, -1, -1, 10]),
        (9, [-1, 1, -1, 10]),
    ],
)
def test_objects_table_rows(task_id, weights):
    np.testing.assert_array_equal(task_table("objects")[task_id - 1], weights)


def test_reacher_tasks_1_to_4_are_one_hot():
    np.testing.assert_array_equal(task_table("reacher")[:4], np.eye(4))


def test_objects_goal_weight_is_10_everywhere():
    np.testing.assert_array_equal(task_table("objects")[:, 3], np.full(9, 10.0))


def test_task_table_returns_a_copy():
    table = task_table("reacher")
    table[0, 0] = 123.0
    assert task_table("reacher")[0, 0] == 1.0


def test_unknown_family_is_rejected():
    with pytest.raises(ValueError, match="reacher"):
        task_table("gridworld-typo")


# ---------------------------------------------------------------------------------------------------
# Task specs
# ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("spec", "ids"),
    [
        ("1-9", [1, 2, 3, 4, 5, 6, 7, 8, 9]),
        ("2,4-6", [2, 4, 5, 6]),
        ("3", [3]),
        (" 1 - 3 , 5", [1, 2, 3, 5]),
        ("9,1", [9, 1]),  # order is kept
        ("4-4", [4]),
    ],
)
def test_parse_task_spec(spec, ids):
    assert parse_task_spec(spec, 9) == ids


@pytest.mark.parametrize(
    "spec",
    ["0", "10", "1-10", "0-3", "5-2", "", "   ", "a", "1-", "1,,2", "1-2-3", "-1", "1.5"],
)
def test_parse_task_spec_rejects_bad_specs(spec):
    with pytest.raises(ValueError, match="1-9"):
        parse_task_spec(spec, 9)


def test_parse_task_spec_message_uses_table_size():
    with pytest.raises(ValueError, match="1-3"):
        parse_task_spec("4", 3)
    assert parse_task_spec("1-3", 3) == [1, 2, 3]


def test_tasks_from_spec():
    ids, weights = tasks_from_spec("reacher", "2,4-6")
    assert ids == [2, 4, 5, 6]
    assert weights.shape == (4, 4)
    np.testing.assert_array_equal(weights, task_table("reacher")[[1, 3, 4, 5]])

    ids, weights = tasks_from_spec("objects", "9")
    assert ids == [9]
    np.testing.assert_array_equal(weights, [[-1, 1, -1, 10]])


def test_tasks_from_spec_rejects_bad_spec():
    with pytest.raises(ValueError, match="1-9"):
        tasks_from_spec("objects", "5-2")


# ---------------------------------------------------------------------------------------------------
# Task validation
# ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("w", [[1, 0, 0, 0], (0.25, -0.25, 0.25, 0.25), np.arange(4, dtype=np.float32)])
def test_validate_task_accepts_numbers(w):
    arr = validate_task(w, 4)
    assert arr.shape == (4,)
    assert arr.dtype == np.float64
    np.testing.assert_array_equal(arr, np.asarray(w, dtype=np.float64))


def test_validate_task_returns_a_new_array():
    w = np.array([1.0, 0.0, 0.0, 0.0])
    arr = validate_task(w, 4)
    w[0] = 5.0
    assert arr[0] == 1.0


@pytest.mark.parametrize(
    "w",
    [
        [1, 0, 0],  # too short
        [1, 0, 0, 0, 0],  # too long
        [[1, 0, 0, 0]],  # 2-D
        1.0,  # scalar
        ["a", 1, 2, 3],  # non-number
        "1,0,0,0",  # a string is not a vector
        None,
        [np.nan, 0, 0, 0],
        [0, np.inf, 0, 0],
        [0, 0, -np.inf, 0],
    ],
)
def test_validate_task_rejects(w):
    with pytest.raises(ValueError, match=r"\(4,\)"):
        validate_task(w, 4)


def test_validate_task_other_phi_dim():
    assert validate_task([1, 2], 2).shape == (2,)
    with pytest.raises(ValueError, match=r"\(2,\)"):
        validate_task([1, 2, 3, 4], 2)
