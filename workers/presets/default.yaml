# default: the papers' ranges (Rouiller et al. 2013 for the domes, Luongo et al. 2020 for DLP), at the
# simulation's production settings; hours on a few cores, meant for a cluster (docs/sweeps.md, "Presets").
# Every field: docs/sweeps.md ("A spec"); the families' axes, units and valid ranges: docs/sweeps.md
# ("Families and axes"), defined once in gamut/families.py.
name: default
description: The PolyJet and DLP gamuts over the papers' parameter ranges.
seed: 2013
profiles: {polyjet: polyjet-black, dlp: dlp}
incidence_deg: [0, 15, 30, 45, 60, 75]
azimuth_deg: [0, 45, 90]
paths: 1000000
bins: 64
splits: 16
retries: 2
dome: {facets: 1000, radius_mm: 2.0}
dlp: {size_mm: [2.0, 2.0], lens: 1x, supersample: 1}
families:
  polyjet_isotropic:
    # Blinn-Phong exponents 1-1500, log-spaced
    m: [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 1500]
    # dome density up to hexagonal close packing pi / (2 sqrt 3) = 0.9069
    alpha: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9069]
    shard: {alpha: 9}
  polyjet_anisotropic:
    nu: [1, 10, 100, 1000]
    nv: [1, 10, 100, 1000]
    alpha: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9069]
    shard: {alpha: 9}
  dlp_noise:
    # noise amplitude A 0.25-3 and frequency B 16-64 cells/mm; the printer's ground noise is the dlp profile's,
    # in every table (an ideal printer without it: compare: {ideal_printer: true}, stored apart)
    A: [0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
    B: [16, 24, 32, 48, 64]
    shard: {B: 5}
  dlp_sinusoid:
    # wavelengths from 50 um (about 7 pixels at the 1x lens) to 400 um
    lambda_u_um: [50, 100, 200, 400]
    lambda_v_um: [50, 100, 200, 400]
    shard: {lambda_v_um: 4}
  dlp_ridges:
    # pitch and facet inclination; every pair fits the 17.8 um a full exposure cures
    pitch_um: [30, 50, 70, 90]
    inclination_deg: [5, 10, 15, 20]
    shard: {inclination_deg: 4}
