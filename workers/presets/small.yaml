# small: every family on a coarse grid, a few minutes on 2 cores: a quick look at the gamut and the benchmarks'
# store (docs/sweeps.md, "Presets"; docs/benchmarks.md).
name: small
description: Every family of both printers on a coarse grid; a quick look at the gamut and the benchmarks' store (the main job matches on the quickstart preset).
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
    m: [10, 100, 1000]
    alpha: [0.3, 0.6, 0.9069]
    shard: {alpha: 3}          # one dome per shard, built once for its three densities
  polyjet_anisotropic:
    nu: [10, 200]
    nv: [10, 200]
    alpha: [0.3, 0.6, 0.9069]
    shard: {alpha: 3}
  dlp_noise:
    # every table carries the dlp profile's ground noise (a print always does)
    A: [0.5, 2.0]
    B: [16, 64]
    shard: {B: 2}
  dlp_sinusoid:
    lambda_u_um: [60, 240]
    lambda_v_um: [60, 240]
    shard: {lambda_v_um: 2}
  dlp_ridges:
    pitch_um: [40, 80]
    inclination_deg: [5, 15]
    shard: {inclination_deg: 2}
