# The paper's Table I: EDEN against OPAL-NFP_10 map by map (AUC, distance, computation,
# elapsed time), gains relative to EDEN on per-map means, times as ratios. The built-in
# buildings stand in for the paper's six HM3D maps (override with --scenes).
name: eden-vs-nfp10
description: per-map table of EDEN vs OPAL-NFP_10 (AUC, distance, computation, time)
paper: Sec. IV-D, Table I
scenes: [office-small, office-medium, two-storey, two-storey-stairwell]
methods: [eden, opal-nfp@10]
reference: eden
runs: 50
profile: falcon-sim
figures: [auc, distance, compute, elapsed]
table: [auc, distance, compute, elapsed]
