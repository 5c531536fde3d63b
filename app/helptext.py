"""The help text of every request field: the CLI's --help, the API's form schema and the UI's hints read
these (:mod:`scanqc.app.requests`)."""

HELP = {
    "voxel": "Global-stage voxel size in file units (default: from the point spacing).",
    "method": "Fine ICP objective: point_to_plane, point_to_point, gicp, colored (geometry and colour: clouds with "
    "colours, RGB-D frames), ndt (normal distributions: LiDAR-like data).",
    "global": "The start pose: ransac (FPFH + RANSAC), fgr (Fast Global Registration) or certified (a maximum "
    "clique of consistent matches, then truncated least squares with the bound it proves; refused when "
    "it proves none).",
    "kernel": "Robust kernel of the fine ICP.",
    "trim": "Trimmed ICP: keep this fraction (0.1-1) of the best pairs.",
    "seed": "Seed of the random choices (same inputs + seed = same answer).",
    "init": "Known 4x4 transform of the moving data into the fixed frame (text or JSON): skips the global stage.",
    "save_aligned": "Also write the source moved into the target frame.",
    "tolerance": "Symmetric band +/- T (CAD units).",
    "upper": "Upper limit of an asymmetric band.",
    "lower": "Lower limit of an asymmetric band (negative = inside).",
    "pass_pct": "Pass when at least this % of points is within tolerance.",
    "max_excursion": "Also fail when any point lies beyond K times the band (2: twice each limit), whatever the "
    "share within: a pass share alone can hide one large defect.",
    "excursion_size": "With --max-excursion: only a region beyond K times the band larger than this (CAD units, "
    "its largest extent) fails; isolated points do not.",
    "watertight": "Repair the fused mesh into a closed, manifold surface (pymeshlab: holes closed, non-manifold edges "
    "and vertices repaired, stray pieces dropped), checked on the result and said in summary.json.",
    "max_triangles": "Decimate the fused mesh to at most this many triangles (quadric edge collapse).",
    "repair_cad": "Repair a CAD mesh with holes before inspection (pymeshlab: holes closed, non-manifold parts "
    "repaired); said in the report. STEP parts need none.",
    "csv": "Write deviations.csv, one row per scan point (off: --no-csv; 10 M rows of text cost time and disk, and "
    "deviation.ply holds the same values).",
    "features": "Measure the STEP part's features and judge its GD&T (PMI); off: the deviation map only.",
    "align_to": "best-fit: the colour map after the best fit to the whole CAD; datums: after moving the scan onto "
    "the drawing's datum reference frame (a STEP part with PMI; the features are measured again there); "
    "rps: onto the --rps reference points.",
    "flexible": "Flexible part inspected in its free state: after the best fit, the nominal is bent toward the scan "
    "by a smooth field (an embedded deformation graph), so bending leaves the map and local defects stay; "
    "the bending taken out is reported.",
    "stiffness": "The flexible field's stiffness length, CAD units (default: a tenth of the part's diagonal): bends "
    "much wider than it are followed, defects much narrower stay.",
    "depth_scale": "Depth image units per metre (default: 1000 for the Redwood layout, 5000 for TUM's).",
    "rgbd_voxel": "TSDF voxel in metres (the odometry's ICP works at a few of them).",
    "keyframe_every": "A keyframe (pose-graph node, loop-closure candidate) every this many frames.",
    "form_filter": "Form values (flatness, cylindricity, sphericity) after a low-pass over this many neighbouring "
    "points, taking the scanner's per-point noise out of the zone (0: the raw zone of the scanned points).",
    "rps": "An RPS reference point (repeatable, with --align rps): x,y,z (along the CAD's normal there) or "
    "x,y,z,dx,dy,dz, CAD frame; together they must fix all six degrees of freedom (3-2-1).",
    "section": "A section (repeatable): z=12.5 (a plane normal to an axis) or px,py,pz,nx,ny,nz, in the CAD's "
    "frame and units; its cut of the scan and the nominal go into the report and section_N.csv.",
    "decision_rule": "simple: a value inside its limits passes; iso14253: it passes only when its expanded "
    "uncertainty (k=2) is inside too, fails only when outside by more, else 'not proven'.",
    "unsigned": "Report unsigned distances.",
    "standard": "How the drawing's sizes are measured: iso (ISO 14405-1 as read here: the least-squares size) or "
    "asme (ASME Y14.5: the actual mating envelope, the largest cylinder inside a hole, the smallest around a pin).",
    "size_method": "A size measured by a method of its own (repeatable): NAME=METHOD, e.g. 'diameter 1=two-point'; "
    "METHOD: least-squares, max-inscribed, min-circumscribed, two-point (ISO 14405-1 LP: the local size nearer a "
    "limit).",
    "shape": "The element: line, plane, circle (in its least-squares plane, as NIST fits it), sphere, cylinder, cone.",
    "fit_method": "least-squares (orthogonal distances, ASME B89.4.10), minimum-zone (Chebyshev: the narrowest "
    "zone holding the points), max-inscribed or min-circumscribed (a circle's, sphere's or cylinder's mating "
    "envelope).",
    "compare_method": "c2c: nearest-neighbour distance of every compared point to the reference cloud; c2m: the "
    "signed distance to a reference mesh (the inspection's); m3c2: distances along local normals at core points, "
    "with a level of detection (LoD95) and the significant change.",
    "normal_scale": "M3C2 normal diameter (repeatable: several scales, the most planar chosen at each core point; "
    "default: from the point spacing and roughness).",
    "projection_scale": "M3C2 projection cylinder's diameter (default: one holding about 30 points).",
    "max_depth": "M3C2 cylinder's half-length along the normal: the largest change it can find (default: from the "
    "scales).",
    "core_spacing": "M3C2 core points: the reference thinned to this spacing (default: half the projection scale).",
    "registration_error": "Registration error added to M3C2's level of detection (default: estimated from the data: "
    "the distances' robust spread that the noise does not explain).",
    "statistic": "M3C2 position of each epoch in a cylinder: mean (spread: standard deviation) or median (spread: "
    "interquartile range).",
    "orientation": "M3C2 normals' orientation: up (+z, for terrain), outward (away from the reference's centre, "
    "consistent over the surface: objects), or an axis.",
    "compare_align": "none: the epochs are in one frame already (surveys); best-fit: ScanQC's registration of the "
    "compared epoch onto the reference; stable: then ICP again on the areas that did not change only.",
    "max_distance": "C2C/C2M: distances beyond this are none (not counted).",
    "local_model": "C2C: distance to a least-squares plane or quadric through the reference's neighbours (less "
    "sampling noise) instead of to the nearest point.",
    "threshold": "C2C/C2M: |distance| beyond this is change, grouped into regions.",
    "odometry_voxel": "The local map's voxel, the frames' unit (default: max range / 100).",
    "max_range": "Points farther from the sensor are dropped (the frames' unit).",
    "min_range": "Points nearer the sensor are dropped (the vehicle itself).",
    "deskew": "Where the frames carry each point's time (a PLY or PCD field t, time, timestamp; LAS GPS time; a "
    "PointCloud2 field), move every point to where the sensor was at mid-sweep, the sensor keeping the last "
    "frame's motion (off: --no-deskew).",
    "map_every": "Put every this many frames into map.laz (0: no map; a long run's memory then stays flat).",
    "loop_closure": "Recognise places seen before (Scan Context, verified by registration) and close the loops in a "
    "pose graph (off: --no-loop-closure).",
    "scan_units": "Units of the scan: mm, cm, m, inch, ft, um.",
    "cad_units": "Units of the CAD: mm, cm, m, inch, ft, um (STEP declares its own).",
    "range": "Colour range +/- R of the deviation map (default: twice the band).",
    "part": "Part name or serial number, for the report.",
    "operator": "Who measured the part, for the report.",
    "instrument": "The scanner or instrument used, for the report.",
    "drawing_revision": "The drawing (CAD) revision inspected against, for the report.",
    "fuse": "Surface fusion of the posed scans.",
    "fusion_voxel": "TSDF voxel / Poisson resolution (default: 2x the point spacing).",
}
