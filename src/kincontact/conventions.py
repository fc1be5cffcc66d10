"""# kincontact conventions

This page is the one place where kincontact's mathematical conventions are written down. The module
`kincontact.conventions` carries the same text; every public docstring that takes or returns a pose,
a twist, a point or surface parameters points here.

## Units
SI throughout: metres, radians, seconds (m/s, rad/s). Nothing in the library assumes a length scale
except through the *characteristic length* `L` that weighs linear against angular velocity (below); its
default is derived from the fingertip surfaces, so scaling every length by the same factor scales every
result by it and changes nothing else.

## Frames and names
- `world`: any fixed frame. Results do not depend on its choice (a rigid transform applied to all poses
  and twists moves the results with it).
- `tip` (one per finger, `S_f,i` of the paper): fixed to the distal link; the fingertip surface is
  described in it and centred at its origin. For the built-in and URDF hands the tip frame's +z points
  along the finger (the surface's apex, colatitude 0) and +x towards the palm side (longitude 0).
- `contact` (`S_fc,i`): the Gauss frame of the tip surface at the contact, see below.
- Names carry frames: `T_world_tip` is the pose of the tip in the world, `R_world_tip` its rotation
  (maps tip coordinates to world coordinates), `p_world_tip` the tip origin in world coordinates,
  `p_tip` a point in tip coordinates.
- A pose is a pair `(R, p)` or a 4x4 homogeneous matrix `[[R, p], [0, 1]]`; arrays are stacked with the
  sample index first, then the finger index: `tip_rot (m, n, 3, 3)`, `tip_pos (m, n, 3)`.
- Rotations must be proper and orthonormal to 1e-6 (checked at the boundary). Quaternions are not used in
  the API; adapters convert (Pinocchio stores (x, y, z, w), MuJoCo (w, x, y, z)).

## Twists
A twist is a 6-vector **linear part first, angular part second**, `V = (v, ω)`, as in the paper. Which
point `v` belongs to and in which axes both parts are written is said with Pinocchio's three words:

| word | `v` is the velocity of the material point at | axes |
|---|---|---|
| `WORLD` | the world origin | world |
| `LOCAL_WORLD_ALIGNED` | the frame's origin | world |
| `LOCAL` | the frame's origin | the frame's own |

The paper's twists (eq. 3, the adjoint `γ₂⁻¹`) are `WORLD` twists. Fingertip logs give
`LOCAL_WORLD_ALIGNED` twists of the tip frame (`tip_lin_vel`, `tip_ang_vel`). Object twists in results
are `WORLD` twists (`object_lin_vel` is the velocity of the object point at the world origin); convert
with `v_at(p) = v + ω × p`. Internally each finger's equations are written `LOCAL_WORLD_ALIGNED` at its
own tip origin and the object twist at the centroid of the tip origins; this keeps the numbers well
scaled and independent of where the world origin lies.

The adjoint of a pose `(R, p)` maps a `LOCAL` twist of that frame to a `WORLD` twist:
`Ad(R, p) = [[R, [p]× R], [0, R]]` (`[a]×` is the cross-product matrix, `[a]× b = a × b`).

A relative twist of the object with respect to finger `i` is `V_o − V_f,i`; its expression in the
contact frame is the paper's contact velocity `v_c,i = (v_x, v_y, v_z, ω_x, ω_y, ω_z)` (`LOCAL` twist
of the contact frame).

## Contact types (per finger)
Constrained components of `v_c` (the paper, section 3.1):

| name | constrained | free relative motion | constraints per finger |
|---|---|---|---|
| `sliding` | `v_z, ω_x, ω_y, ω_z` | translation tangent to the surface | 4 |
| `rolling` (plain rolling) | `v_x, v_y, v_z, ω_z` | rotation about a tangent axis through the contact | 4 |
| `rolling_twist` (rolling with twist) | `v_x, v_y, v_z` | any rotation about an axis through the contact | 3 |

With `rolling_twist` only the contact *point* enters the equations; with `sliding` only the normal
(and only up to sign); with `rolling` point and normal.

## Surfaces and surface parameters
Every fingertip surface is a smooth closed convex surface that contains the tip origin, described in tip
coordinates. Two descriptions are used:

1. **Ray direction (internal, pole-free).** A contact is stored as the unit vector `s` (tip coordinates)
   of the ray from the tip origin through the contact point: `p_tip = f(s) = ρ(s) s`. Identification and
   the observer step on the unit sphere (`s ← normalise(s + e₁ δ₁ + e₂ δ₂)` with an orthonormal tangent
   basis `e₁, e₂` at `s`), so the apex is an ordinary point.
2. **Chart `u = (u₁, u₂)` (reported).** `u₁` is the longitude of `s` about the tip's z axis, measured from
   +x towards +y; `u₂` is its colatitude, 0 at the apex (+z): `s = (sin u₂ cos u₁, sin u₂ sin u₁, cos u₂)`.
   For a sphere this is the paper's chart (longitude 0 on the palm side, "latitude" 0 at the north pole;
   the paper's "latitude" is this colatitude). `u₁ ∈ (−π, π]`, `u₂ ∈ [0, π]`. At the apex `u₁` is
   undefined (reported as 0) and chart covariances are not reported there.

The **Gauss frame** at `u` (the contact frame, eq. 1) has `x = ∂f/∂u₁ / |∂f/∂u₁|`, `z` = the outward unit
normal, `y = z × x`. (With this chart eq. 1's `z = x × y` taken literally would point inward, so `y`
points along `−∂f/∂u₂`, "north".) Montana's quantities in that frame:
- metric `M = [x y]ᵀ [∂f/∂u₁ ∂f/∂u₂]` (2x2; for a sphere `diag(r sin u₂, −r)`),
- curvature `K = [x y]ᵀ S [x y]` (2x2 symmetric, positive for convex surfaces), `S = dn/dp` the shape
  operator (Weingarten map) in tip coordinates,
- torsion `T = yᵀ [∂x/∂u₁ ∂x/∂u₂] M⁻¹` (1x2; for a sphere `(cot u₂ / r, 0)`).

Surfaces: `Sphere(radius)`; `Ellipsoid(semi_axes)` with semi-axes along the tip x, y, z axes;
`Capsule(radius, half_length)`: a cylinder of that radius along the tip z axis from `−half_length` to
`+half_length`, closed by hemispheres, the apex at `z = half_length + radius`; `ImplicitSurface(phi, grad,
hess)`: a user's smooth convex surface `{p : φ(p) = 0}`, `φ < 0` inside.

## Contact kinematics (rolling of the contact over the surfaces)
For two convex bodies touching at a point with finger normal `n` (= −object normal), relative velocity of
the object with respect to the finger `(v, ω)` at the contact (the part of `v` along `n` is zero while in
contact), and shape operators `S_f`, `S_o` (each with respect to its own outward normal, written in a
common tangent basis), the contact point moves over the finger surface with tangential velocity
`ċ_f = (S_f + S_o)⁻¹ (ω × n + S_o v)` and over the object with `ċ_o = ċ_f − v`. This is Montana's contact
equation written without chart (his `u̇_f = M_f⁻¹ (K_f + K̃_o)⁻¹ (…)`); the paper's dynamic step is its
special case `S_o = 0` (object locally a plane). Montana's own sign conventions differ (his
`(−ω_y, ω_x)` is our `ω × n` for the relative velocity of the finger with respect to the object).

## Weighting of linear against angular velocity
The measured fingertip twists enter a least-squares fit. Their default weighting is a covariance
`diag(L² I₃, I₃) σ²` per finger (`LOCAL_WORLD_ALIGNED` at the tip origin): one radian per second of
angular velocity weighs as much as `L` metres per second of the tip origin's velocity. `L` defaults to the
mean characteristic size of the fingertips (the radius of a sphere). A user's covariance replaces it;
covariances are given `LOCAL_WORLD_ALIGNED` at the tip origin, as 6x6 per finger or per sample.
A given covariance is floored by `COV_FLOOR` (1e-4) of its largest eigenvalue, added isotropically in
that metric (`kincontact.measure.whitening`): a finger with fewer than six joints has a singular twist
covariance, and the directions it cannot move in are then trusted strongly, not infinitely.
`Hand.fingertip_log(joint_log, joint_cov, q_cov)` propagates joint-velocity noise through the Jacobian
and joint-angle noise through the change of the Jacobian and of the tip position.

## Observer state
The observer's state per finger is the ray direction `s` of the contact (a step `δ ∈ R²` in the tangent
basis of the unit sphere) and, by default, an isotropic curvature `κ ≥ 0` (1/m) of the object at that
contact (a sphere of radius `1/κ`; 0 is a plane, the paper's assumption). Covariances are reported for
the contact point in tip coordinates (`point_cov_tip`, m², rank 2: tangent to the surface).
"""

DOC_PAGE = "docs/conventions.md"
