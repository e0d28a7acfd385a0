# quickstart: the main job's gamut (gamut quickstart, docs/cli.md), made for matching in a few minutes on 2 cores: the
# production grid (64 x 64 bins, 300k paths) and every family, with the axes the example targets fall on sampled finer
# than `small` (docs/sweeps.md, "Presets"; its cost: docs/benchmarks.md, "The main job and the tests").
name: quickstart
description: Every family of both printers, sampled for matching the main job's example targets (plastics, resins, brushed).
seed: 2013
profiles: {polyjet: polyjet-black, dlp: dlp}
incidence_deg: [0, 30, 60]
azimuth_deg: [0, 90]
paths: 300000
bins: 64
splits: 16
retries: 2
dome: {facets: 400, radius_mm: 2.0}
dlp: {size_mm: [1.0, 1.0], lens: 1x, supersample: 1}
families:
  polyjet_isotropic:
    # Blinn-Phong exponents a factor of about 3 apart from satin (10) to glossy (1000); alpha is solved between points
    m: [10, 30, 100, 300, 1000]
    alpha: [0.3, 0.6, 0.9069]
    shard: {alpha: 3}
  polyjet_anisotropic:
    # brushed: a wide lobe across (nu) and a narrow one along (nv)
    nu: [10, 50]
    nv: [50, 400]
    alpha: [0.3, 0.6, 0.9069]
    shard: {alpha: 3}
  dlp_noise:
    # every table carries the dlp profile's ground noise; amplitude from smooth to rough, frequency 16-64 cells/mm
    A: [0.5, 1.0, 2.0]
    B: [16, 32, 64]
    shard: {B: 3}
  dlp_sinusoid:
    lambda_u_um: [60, 240]
    lambda_v_um: [60, 240]
    shard: {lambda_v_um: 2}
  dlp_ridges:
    pitch_um: [40, 80]
    inclination_deg: [5, 15]
    shard: {inclination_deg: 2}
