# The paper's Sec. IV-B and Fig. 5: do language-model selectors help when the OPAL decision
# scaffold is held fixed? Every selector at r_v = 3.5 m, with the two global geometric
# policies as references; gains relative to OPAL-NF_global.
# The paper flies six HM3D maps; the built-in buildings stand in for them here
# (override with --scenes). 50 runs over 25 starts a map, as in the paper.
name: lm-vs-geometric
description: language-model selectors (V, OF, L) vs no-model OPAL at r_v = 3.5 m
paper: Sec. IV-B, Fig. 5
scenes: [office-small, office-medium, two-storey, two-storey-stairwell]
methods: [opal-nf@global, opal-nfp@global, opal-nfp@3.5, opal-v@3.5, opal-of@3.5, opal-l@3.5]
reference: opal-nf@global
runs: 50
profile: falcon-sim
figures: [auc, distance, elapsed, elapsed_minus_pan]
table: [auc, distance, compute, elapsed]
