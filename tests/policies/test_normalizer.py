import numpy as np

from cmdp.policies import RunningNormalizer


def test_batched_updates_equal_statistics_of_all_data():
    rng = np.random.default_rng(0)
    data = rng.normal(3.0, 2.0, size=(1000, 4))
    norm = RunningNormalizer((4,))
    for chunk in np.array_split(data, 17):
        norm.update(chunk)
    np.testing.assert_allclose(norm.mean, data.mean(0), rtol=1e-12)
    np.testing.assert_allclose(norm.var, data.var(0), rtol=1e-10)
    out = norm.normalize(data)
    np.testing.assert_allclose(out.mean(0), 0.0, atol=1e-5)
    np.testing.assert_allclose(out.std(0), 1.0, atol=1e-4)


def test_state_dict_round_trip_and_clip():
    norm = RunningNormalizer((2,), clip=5.0)
    norm.update(np.array([[0.0, 1.0], [2.0, 3.0]]))
    other = RunningNormalizer((2,), clip=5.0)
    other.load_state_dict(norm.state_dict())
    x = np.array([[1e6, -1e6]])
    np.testing.assert_array_equal(other.normalize(x), norm.normalize(x))
    assert np.all(np.abs(norm.normalize(x)) <= 5.0)
