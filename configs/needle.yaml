# The suture needle and its three green marker bands: the model `estimation.needle.NeedleModel` reads,
# and the geometry the simulator should build and paint (so that both sides agree).
#
# Frame: origin at the circle centre, z along the plane normal, x toward the tail marker; the arc runs
# counter-clockwise about z from the tail end (swage/suture side) to the tip. SI units (m, rad).
needle:
  # 12 mm arc radius: a 1/2-circle needle of ~38 mm arc length, typical of the 26 mm-chord needles used
  # for urethrovesical anastomosis (and the MuJoCo probe of docs/stack.md).
  radius: 0.012
  # 0.8 mm wire (docs/stack.md probe: wire radius 0.4 mm).
  wire_diameter: 0.0008
  # The paper's needle is a 1/2-circle (Fig. 2): pi rad.
  arc_span: 3.141592653589793
  # Band centres as arc angles from the tail end [rad]: 20 deg, 80 deg, 165 deg.
  # - Deliberately asymmetric: the chords tail-middle (12.0 mm) and middle-tip (16.2 mm) differ by 4.2 mm,
  #   so the automatic initialisation can tell tail from tip by the marker triangle alone (a symmetric
  #   layout would make the two ends indistinguishable without a time history).
  # - Spread over 145 deg of arc: the triangle is far from collinear, so the plane normal is well set.
  # - The tip marker sits 15 deg (3.1 mm of arc) from the point, where a tool does not grasp.
  marker_arc: [0.3490658503988659, 1.3962634015954636, 2.8797932657906435]
  # 3 mm bands: at 150 mm and f = 800 px a band is ~16 px long and ~4 px wide (> 60 px of area), enough
  # for a stable centroid; short enough (14 deg of arc) that its centroid stays on the arc (< 0.02 mm off).
  band_length: 0.003
  # Outer diameter of the bands; 0 = painted on the wire (the paper's needle; the synthetic renders). The
  # simulator paints its bands as 1.0 mm straight sleeves over the 0.8 mm wire (the thinnest straight band
  # that covers the curved wire along its 3 mm: sagitta 0.09 mm), ~1.25x the area predicted here; the
  # trial refuses a sim whose bands are thicker than a painted one (experiments.trial.sim_config_for).
  band_diameter: 0.0
