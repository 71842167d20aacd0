"""model.predictor: a checkpoint loaded once, depth from numpy batches, bit for bit what
predict_depth makes of one sample (evaluate's numbers and predict's PNGs do not move)."""

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="torch is the [train] extra: pip install -e '.[train]'")

from laserline.geometry.camera import Size  # noqa: E402
from laserline.model.data import RecordsDataset  # noqa: E402
from laserline.model.predictor import Predictor, median_refine, predict_depth  # noqa: E402
from laserline.model.train import CONFIGS, train  # noqa: E402
from laserline.records import RecordSet  # noqa: E402


@pytest.fixture(scope="module")
def checkpoint(tiny_records, tmp_path_factory):
    return train([str(tiny_records)], tmp_path_factory.mktemp("m") / "m", CONFIGS["tiny"], iters=3, progress=False)


@pytest.fixture(scope="module")
def predictor(checkpoint):
    return Predictor.load(checkpoint)


def _by_predict_depth(predictor, records, refine):
    """Each sample's depth as the tasks made it before the Predictor: RecordsDataset items into predict_depth."""
    rs = RecordSet(records)
    data = RecordsDataset([records], "64x48", None, verify=False, reference_column=predictor.reference_column)
    return [
        predict_depth(predictor.net, data[i], rs.row(i, ["depth"])["depth"].shape, refine, "cpu")
        for i in range(len(rs))
    ]


def test_median_refinement_removes_a_spike():
    d = torch.ones(1, 1, 7, 7)
    d[0, 0, 3, 3] = 50.0
    assert median_refine(d)[0, 0, 3, 3].item() == 1.0


def test_metadata_input_size_and_reference(predictor, tiny_records):
    rs = RecordSet(tiny_records)
    assert predictor.meta.iteration == 3 and predictor.reference_column == "reference"
    assert predictor.input_size(Size(640, 480)) == Size(64, 48)
    assert predictor.reference_spec == rs.reference_spec
    predictor.check_records(rs)
    rgb, ref = predictor.record_inputs(rs, 1)
    s = rs.row(1, ["rgb_64x48", "reference_64x48"])
    assert rgb.dtype == np.uint8 and rgb.shape == (48, 64, 3) and np.array_equal(rgb, s["rgb_64x48"])
    assert ref.dtype == np.float32 and np.array_equal(ref, s["reference_64x48"])


@pytest.mark.parametrize("refine", [True, False])
def test_one_sample_at_a_time_is_predict_depth_bit_for_bit(predictor, tiny_records, refine):
    rs = RecordSet(tiny_records)
    want = _by_predict_depth(predictor, tiny_records, refine)
    for i in range(len(rs)):
        rgb, ref = predictor.record_inputs(rs, i)
        got = predictor.predict(rgb[None], ref[None], (480, 640), refine)
        assert got.shape == (1, 480, 640) and got.dtype == np.float32
        assert np.array_equal(got[0], want[i])


def test_a_batch_is_close_to_one_at_a_time(predictor, tiny_records):
    """Measured on CPU (torch 2.13, 2 threads): a batch of 2 to 6 differs from one sample at a time
    by up to 1.4e-6 m on about a quarter of the pixels (the convolutions' algorithms change with
    the batch size), so the tasks predict one sample at a time; a batch is close, not equal."""
    rs = RecordSet(tiny_records)
    inputs = [predictor.record_inputs(rs, i) for i in range(len(rs))]
    rgb, ref = np.stack([a for a, _ in inputs]), np.stack([b for _, b in inputs])
    many = predictor.predict(rgb, ref, (480, 640))
    one = np.stack([predictor.predict(rgb[i : i + 1], ref[i : i + 1], (480, 640))[0] for i in range(len(rs))])
    assert many.shape == one.shape == (len(rs), 480, 640)
    np.testing.assert_allclose(many, one, rtol=0, atol=1e-5)
    assert predictor.predict(rgb[:0], ref[:0], (480, 640)).shape == (0, 480, 640)


def test_bad_shapes_are_refused_naming_the_argument(predictor):
    rgb = np.zeros((1, 48, 64, 3), np.uint8)
    with pytest.raises(ValueError, match="rgb must be"):
        predictor.predict(rgb[0], np.zeros((48, 64), np.float32), (480, 640))
    with pytest.raises(ValueError, match="reference must be"):
        predictor.predict(rgb, np.zeros((1, 48, 60), np.float32), (480, 640))
    with pytest.raises(ValueError, match="out_shape"):
        predictor.predict(rgb, np.zeros((1, 48, 64), np.float32), (0, 640))


def test_predict_writes_the_pngs_and_evaluate_the_numbers_of_predict_depth(
    checkpoint, predictor, tiny_records, tmp_path
):
    """The PNGs of ``predict --records`` and the metrics of ``evaluate`` are those of the depth
    predict_depth makes of each sample (the tasks before the Predictor), byte for byte and number
    for number."""
    from laserline.evaluation.metrics import NYU_PROTOCOL, image_metrics, mean_metrics
    from laserline.tasks.evaluate import evaluate_checkpoint
    from laserline.tasks.predict import predict_records, write_depth_png

    rs = RecordSet(tiny_records)
    want = _by_predict_depth(predictor, tiny_records, True)
    paths = predict_records(checkpoint, tiny_records, tmp_path / "p")
    (tmp_path / "q").mkdir()
    for i, path in enumerate(paths):
        other = write_depth_png(tmp_path / "q" / path.name, want[i])
        assert path.read_bytes() == other.read_bytes()
    result = evaluate_checkpoint(checkpoint, tiny_records, input_pixels="include")
    gts = [rs.row(i, ["depth"])["depth"].astype(np.float64) for i in range(len(rs))]
    expected = mean_metrics([image_metrics(want[i], gts[i], NYU_PROTOCOL) for i in range(len(rs))])
    assert {k: result[k] for k in expected} == expected
