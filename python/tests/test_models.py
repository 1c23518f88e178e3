"""The bundled models by alias: S and its upright variant S-upright."""
import numpy as np

import dedode_cpp


def test_upright_variant_of_s_is_plain_dual_softmax(image_a):
    """S-upright: S's upright descriptor, found by alias, matched without steerer or LightGlue."""
    ex = dedode_cpp.Extractor("S", "S-upright", width=160, height=128, num_keypoints=200)
    assert ex.descriptor_path.endswith("dedode_descriptor_S_upright.pth") and ex.descriptor_dim == 128
    m = ex.matcher()
    assert m.type == "dual-softmax" and m.steerer == ""
    steerable = dedode_cpp.Extractor("S", "S", width=160, height=128, num_keypoints=200)
    assert steerable.matcher().steerer.startswith("SO2") and steerable.matcher().type == "lightglue"
    fa = ex.extract(image_a)
    assert len(m.match(fa, fa)) > 190  # an image against itself
    d = dedode_cpp.dedode_descriptor_S(upright=True).describe_keypoints(
        {"image": dedode_cpp.dedode_detector_S().read_image(image_a, H=128, W=160)},
        dedode_cpp.to_normalized_coords(fa.keypoints[None] * [160 / fa.width, 128 / fa.height], 128, 160))
    np.testing.assert_allclose(d["descriptions"][0], fa.descriptions, atol=1e-4)
