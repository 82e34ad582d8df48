# The paper's Sec. IV-C/D and Fig. 6: the reachable-vicinity radius r_v of OPAL-NFP
# (3.5, 5, 10 m and global) against the EDEN- and FALCON-style baselines; gains relative
# to EDEN. The built-in buildings stand in for the paper's six HM3D maps (override with
# --scenes). 50 runs over 25 starts a map, as in the paper.
name: radius-sweep
description: OPAL-NFP at r_v = 3.5, 5, 10 m and global vs EDEN and FALCON
paper: Sec. IV-C, IV-D, Fig. 6
scenes: [office-small, office-medium, two-storey, two-storey-stairwell]
methods: [opal-nfp@3.5, opal-nfp@5, opal-nfp@10, opal-nfp@global, eden, falcon]
reference: eden
runs: 50
profile: falcon-sim
figures: [auc, distance, elapsed, elapsed_minus_pan, compute]
table: [auc, distance, compute, elapsed, elapsed_minus_pan]
