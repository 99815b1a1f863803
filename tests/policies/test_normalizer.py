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


class PlainNormalizer(RunningNormalizer):
    """The normaliser's arithmetic before its wrapper-free rewrite: numpy's mean / var / clip."""

    def update(self, batch):
        batch = np.asarray(batch, dtype=np.float64).reshape(-1, *self.mean.shape)
        self.merge(batch.mean(axis=0), batch.var(axis=0), float(batch.shape[0]))

    def normalize(self, obs):
        out = (np.asarray(obs, dtype=np.float64) - self.mean) / np.sqrt(self.var + self.eps)
        return np.clip(out, -self.clip, self.clip).astype(np.float32)


def test_update_and_normalize_equal_numpys_mean_var_and_clip_bit_for_bit():
    """Catches the rollout's per-step normaliser (update with 1-3 rows, then normalise) departing from
    numpy's mean/var/clip by a single bit, which would change a fixed seed's whole run; also the clip of
    infinities and NaN passing through as np.clip lets it."""
    rng = np.random.default_rng(1)
    fast, plain = RunningNormalizer((11,)), PlainNormalizer((11,))
    for step in range(300):
        batch = rng.normal(rng.normal(size=11), 3.0, size=(1 + step % 3, 11)) * 10.0 ** rng.integers(-3, 4)
        fast.update(batch)
        plain.update(batch)
        np.testing.assert_array_equal(fast.mean, plain.mean)
        np.testing.assert_array_equal(fast.var, plain.var)
        np.testing.assert_array_equal(fast.normalize(batch), plain.normalize(batch))
    odd = np.array([[np.inf, -np.inf, np.nan, 1e300, 0.0, 1.0, -1.0, 2.0, 3.0, 4.0, 5.0]])
    np.testing.assert_array_equal(fast.normalize(odd), plain.normalize(odd))
    assert fast.count == plain.count
