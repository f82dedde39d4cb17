# Mango on tree from a Kinect v2 folder of frames (seed 002): lit fruit at about 2 m, night imaging.
# Input: a folder with camera.yaml (see docs/folder-input.md); depth registered to colour by fieldsize.
# Pixel numbers are the paper's, for the Kinect v2 colour camera at full resolution (f about 1060 px).
name: mango-kinect2
description: Mango from a Kinect v2 folder at 1.5-2.5 m at night; seed 002's chain (Otsu on L*, a*/b* window, stalk filter, ellipse tests, 2x2 centre depth, box thin-lens size).
detector:
  name: color
  options:
    class_name: mango
    ranges:
      - {hue_deg: [0, 360], saturation: [0.0, 1.0], value: [0.0, 1.0]}   # no HSV gate: the paper thresholds in Lab
    otsu_lightness: true     # Otsu on L* separates the lit fruit from the darker canopy
    lab_a: [-25, 25]         # then leaf and branch colours go: -25 <= a* <= 25 ...
    lab_b: [-20, 35]         # ... and -20 <= b* <= 35
    open_px: 0               # the paper's cleaning is by area, not by shape:
    close_px: 0
    min_area_px: 300         # area opening: objects under 300 px removed
    fill_holes_px: 300       # closing: holes under 300 px filled
    max_area_px: 20000
    stalk_filter_px: 8       # w = 8, some 14 mm at 2 m
    ellipse_tests:
      area_px: [640, 14200]  # the paper's 1000-8000 px at 2 m, scaled by (2 m / z)^2 to 1.5-2.5 m
      min_area_ratio: 0.97
      max_eccentricity: 0.75
      max_box_excess_px: 4   # the paper's value at 2 m
sampler:
  name: center-window
  options:
    window_px: 2             # mean of the 2x2 pixels at the box centre
    min_depth_mm: 800        # fruit nearer than 0.8 m: out_of_range, not sized (as in the paper)
    max_depth_mm: 4500       # nor beyond 4.5 m, the end of the Kinect v2 range (not in the paper)
    fallback_radius_px: 2    # not in the paper: a depth hole at the centre takes the nearest ring with depth
sizer:
  name: bbox-thin-lens       # the paper found the component's box more accurate than the ellipse axes
recording:
  rerun: true
  jpeg_quality: 85
  depth: true
# Mass from length and width (seed 002, after Anderson et al.): M = k L ((W+T)/2)^2 with k 0.49-0.51;
# the camera sees W or T, so (W+T)/2 is taken as the width it measured. Mango hang: L is the height.
mass:
  k: 0.5
  length: height
# Tray counts for `fieldsize export` (seed 002): a 7 kg tray holds 10 (mean fruit 700 g) to 22 fruit
# (320 g); each class ends halfway between the mean fruit mass of its count and the next larger fruit's.
grades:
  trays-7kg:
    axis: mass
    description: Australian 7 kg mango tray counts by mean fruit mass 7000 g / count (seed 002)
    classes:
      - {name: undersize, max_g: 302}   # lighter than a 22-count fruit by more than half a step
      - {name: "22", max_g: 334}        # 318 g
      - {name: "20", max_g: 369}        # 350 g
      - {name: "18", max_g: 413}        # 389 g
      - {name: "16", max_g: 469}        # 438 g
      - {name: "14", max_g: 519}        # 500 g
      - {name: "13", max_g: 561}        # 538 g
      - {name: "12", max_g: 610}        # 583 g
      - {name: "11", max_g: 668}        # 636 g
      - {name: "10"}                    # 700 g and heavier
