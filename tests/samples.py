"""The sample the pipeline's tests simulate.

What those tests check is the service around Yade (the queue, the crash safety, the cluster, the HTTP round trip),
not the rock: they run on a prism a third the tiny preset's size, 164 spheres, 5–8 s a triaxial test against
12–35 s at the tiny preset's 478 (measured side by side at σ3 = 0, 1 and 5 MPa with Table 3.2's
microparameters). Its strength still grows with confinement (peak σd 21, 33 and 75 MPa). The physics itself is
tested at the tiny preset (tests/yade_scripts/).
"""

from demcal.presets import SampleGeometry

PIPELINE_SAMPLE = SampleGeometry(width_mm=7.0, height_mm=14.0, mean_radius_mm=0.8)
PIPELINE_SAMPLE_REQUEST = {"width_mm": PIPELINE_SAMPLE.width_mm, "height_mm": PIPELINE_SAMPLE.height_mm,
                           "mean_radius_mm": PIPELINE_SAMPLE.mean_radius_mm}
"""The same sample as a calibration request's `sample`."""
