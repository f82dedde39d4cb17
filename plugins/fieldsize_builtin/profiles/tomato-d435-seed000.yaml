# Seed 000 as published (Chimuando et al.): k-means foreground depth + gradient planar filter, and size
# from the k-means (k=2) depth contour by thin lens. The same detector as tomato-d435, for comparison.
name: tomato-d435-seed000
description: Tomatoes with a RealSense D435; seed 000's k-means planar depth and depth-contour size, as in the paper.
detector:
  name: color
  options:
    class_name: tomato
    ranges:
      - {hue_deg: [330, 60], saturation: [0.4, 1.0], value: [0.15, 1.0]}   # red (ripe) to yellow-orange (breaker)
    open_px: 3
    close_px: 7
    min_area_px: 150
    split_touching: true    # touching fruit become one detection each
sampler:
  name: kmeans-planar
  options:
    k: 5
    gradient_a: 0.01
    front_glass_offset_mm: 4.2
sizer:
  name: depth-contour
recording:
  rerun: true
  jpeg_quality: 85
  depth: true
# Mass from height and width: a spheroid of density 1 g/cm^3 has M = (pi/6) L W^2 = 0.52 L W^2 (g, cm).
mass:
  k: 0.52
  length: height
