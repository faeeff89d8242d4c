"""The analysis layer: what is measured, computed and written about a run.
It reads what the scenario layer builds and runs; it drives no hardware.

    metrics          figures of merit and health flags of a finished run
    ds_rollout       the pure DS of a node, integrated without the robot
    body_clearance   the bodies' clearances to whole-body balls (SceneGraph)
    run_files        simulate's files: metrics.json, logs.npz, plots, recording
    plots            the PNG figures (paper Fig. 4a-c and the limits)
    visualization    the Meshcat scene, paths and markers of a run
    ds_fan           the S^2 DS from a fan of initial velocities (ds's files)
    graph_files      graph's files: the diagram (graphviz) and the tree (SVG)
    tree_graph       a PBDS tree as SVG
    campaign_draws   a campaign's random scenes and their rejection rules
    campaign         a campaign's runs, engines (processes, Ray) and summary
    benchmark        the controller's cost per step (and a --compare worker)
    benchmark_compare  versions measured against each other
"""
