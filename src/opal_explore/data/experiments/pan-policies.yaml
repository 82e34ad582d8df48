# The paper's future work, measured (issue 20): OPAL-NFP_10's 360-degree pan at every branch
# point against the cheaper pan policies (decision/pan_policy.py, docs/pan-study.md): partial
# (only the sectors with unknown space in reach), gated (no pan when it could not change the
# choice), in-flight (no stop: the yaw sweeps those sectors on the way) and gated-partial (the
# gate, then only the sectors), with EDEN and FUEL
# for scale; gains relative to the full pan. The built-in buildings; add the shared scenes
# with --scenes (opal scenes fetch complex_office octa_maze first). One run per start.
name: pan-policies
description: OPAL-NFP_10 under each pan policy (full, partial, gated, in-flight, gated-partial) vs EDEN and FUEL
paper: Sec. IV-D and V (future work), issue 20
scenes: [office-small, office-medium, two-storey, two-storey-stairwell]
methods: [opal-nfp@10+full, opal-nfp@10+partial, opal-nfp@10+gated, opal-nfp@10+in-flight,
          opal-nfp@10+gated-partial, eden, fuel]
reference: opal-nfp@10+full
runs: 25
profile: falcon-sim
figures: [elapsed_vs_auc, auc, distance, elapsed, pan]
table: [auc, distance, compute, elapsed, elapsed_minus_pan, pan]
