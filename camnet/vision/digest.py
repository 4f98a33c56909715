"""Feature digests (paper 001 §III-B): a camera's SIFT features, chosen strong and spread, PCA-compressed into one
fixed-length wire message that its neighbours match against their own images (camnet/vision/matching.py).

Pipeline, per image:

1. `extract_features`: SIFT keypoints and 128-D descriptors from OpenCV (`cv2.SIFT_create`) on the grey image, and
   each feature's *strength*: the harmonic mean det/trace of the scale-normalised gradient second-moment matrix at
   the feature's scale (the paper's "strength measure based on the eigenvalues of the local gradient matrix",
   after Brown et al. [37]). OpenCV has no per-keypoint structure tensor, so it is computed here on a half-octave
   image pyramid (cv2 filters) and sampled at each keypoint; `strength="response"` uses SIFT's own DoG contrast.
2. `kd_select`: a 2-D k-d tree over the feature positions with c cells (each node split at the median of the axis
   with the larger variance; c need not be a power of two: a node of c cells splits its features ⌊c/2⌋ : ⌈c/2⌉), and
   the ⌊M/c⌋ strongest features of each cell. The paper stops there; here the digest is topped up to exactly
   min(M, N) features with the strongest features not yet chosen (the c·⌊M/c⌋ < M remainder and any cell that
   held fewer than ⌊M/c⌋), so every digest of an image with ≥ M features has the same length. SIFT repeats a
   keypoint at one position with a second orientation; only the strongest of such twins competes for a slot.
3. `pca_basis`: the mean v̄ and the top-K principal directions Q (128×K) of *all* N descriptors, and the selected
   features' coefficients p_j = Qᵀ(v_j − v̄) (Eq. (1)'s digest {v̄, Q, p_1..p_M, (x, y)_1..M}).
4. `FeatureDigestMsg`: the digest as a wire message (type 0x50), quantised to one byte a number (below);
   `FeatureDigestMsg.descriptors()` decodes the approximate descriptors v̂_j = v̄ + Q p_j.

Quantisation and length. Eq. (1) gives L = b(128(K + 1) + M(K + 2)) bytes for b bytes a number. Here b = 1 for
the descriptor part and 2 for positions: v̄ as u8 (SIFT descriptors from OpenCV are integers 0..255), Q and the
p_j as int8 codes with one float16 scale per principal component (each component's entries are within its
largest by 1/127; the components' ranges differ by an order of magnitude, so one scale each), positions as the
wire codec's u16 pixel codes (1/16 px). On dead-leaves textures this moves a decoded descriptor by ≈ 2–3 (of
≈ 400, the norm of v − v̄), which adds ≈ 0.1 to the mean error of ≈ 200–290 from truncating to K = 24..8
components, so one byte a number costs nothing measurable while halving float16's length. With the 15-byte
header (wire header included):

    L(M, K) = 143 + 132 K + M (K + 4) bytes      (`digest_length_bytes`)

Defaults (`DigestOptions`), the operating point of the ROC study on the textured world
(tests/bench/bench_vision_graph_roc.py, docs/vision_graph.md "ROC"): M = 411 features, K = 16 components, L = 10 475
bytes (83 800 bits), the length of the paper's Fig. 3 digest (M = 256, K = 24) spent on more features and fewer
components; τ = 20 correspondences in *both* directions (`edge_rule="min"`). Chosen on two seeds of each scene kind
as the largest P_d at P_fa ≤ 0.05: P_d 0.88 at P_fa 0.049 there, P_d 0.80 at P_fa 0.034 on two held-out seeds; every
(M, K) from K = 8 to 24 at this L lies within 0.035 of it (within noise), sending every feature uncompressed (≈ 130
kB) gains nothing, and the ≈ 5 kB digests lose 0.03 (the best, M = 317, K = 8) or more. c = 16 cells: ≈ 26 features
a cell, a 4×4-like partition of a 640×480 image into cells of ≈ 160×120 px, small enough that one textured patch
cannot take the digest. Every knob lives in `DigestOptions`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from camnet.errors import InputError, WireError
from camnet.wire import HEADER_BYTES, PX_OFFSET, PX_SCALE, register

DESCRIPTOR_DIM = 128
_PX_MAX_CODE = 0xFFFF


@dataclass(frozen=True)
class DigestOptions:
    """The feature digest's and its matching's parameters (the ROC study varies n_features, n_dims, n_cells and
    edge_threshold; docs/vision_graph.md says why each default)."""

    n_features: int = 411  # M: features in the digest
    n_dims: int = 16  # K: principal components per descriptor
    n_cells: int = 16  # c: k-d tree cells, ⌊M/c⌋ strongest features each
    edge_threshold: int = 20  # τ: an edge when the epipolar-consistent correspondences ≥ τ
    edge_rule: str = "min"  # the undirected edge from the two directed scores: "min" (both ≥ τ), "max" (either)
    strength: str = "harris"  # "harris" (the paper's gradient-matrix strength) or "response" (SIFT's DoG contrast)
    max_detected: int = 0  # cap on SIFT features per image (0: all); the receiver's full list uses the same cap
    descriptor_space: str = "project"  # where the ratio test compares: "project" (K-D) or "reconstruct" (128-D)
    ratio: float = 0.7  # Lowe's ratio d1/d2 for a putative match
    grow_ratio: float = 0.9  # the looser ratio when growing along the epipolar lines
    ransac_px: float = 1.5  # MAGSAC's threshold (px) on the fundamental matrix
    epipolar_px: float = 2.0  # a correspondence is epipolar-consistent within this distance (px) to both lines
    ransac_confidence: float = 0.999
    ransac_max_iters: int = 5000

    def __post_init__(self) -> None:
        if not 1 <= self.n_dims <= DESCRIPTOR_DIM:
            raise InputError(f"n_dims (K) must be in 1..{DESCRIPTOR_DIM}, found {self.n_dims}")
        if not 1 <= self.n_features <= 0xFFFF:
            raise InputError(f"n_features (M) must be in 1..65535, found {self.n_features}")
        if not 1 <= self.n_cells <= self.n_features:
            raise InputError(f"n_cells (c) must be in 1..M = {self.n_features}, found {self.n_cells}")
        if self.edge_threshold < 1:
            raise InputError(f"edge_threshold (τ) must be ≥ 1, found {self.edge_threshold}")
        if self.edge_rule not in ("min", "max"):
            raise InputError(f"edge_rule must be 'min' or 'max', found {self.edge_rule!r}")
        if self.strength not in ("harris", "response"):
            raise InputError(f"strength must be 'harris' or 'response', found {self.strength!r}")
        if self.descriptor_space not in ("project", "reconstruct"):
            raise InputError(f"descriptor_space must be 'project' or 'reconstruct', found {self.descriptor_space!r}")
        if not 0 < self.ratio <= self.grow_ratio <= 1:
            raise InputError(f"ratios must satisfy 0 < ratio ≤ grow_ratio ≤ 1, found {self.ratio}, {self.grow_ratio}")
        if self.ransac_px <= 0 or self.epipolar_px <= 0:
            raise InputError("ransac_px and epipolar_px must be positive")


# --------------------------------------------------------------------------------------------
# Features
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ImageFeatures:
    """An image's SIFT features: position (px, (0, 0) the top-left pixel's centre), descriptor, strength, scale."""

    xy_px: np.ndarray  # (N, 2) float64
    descriptors: np.ndarray  # (N, 128) float32
    strength: np.ndarray  # (N,) float64: what the digest's selection ranks by
    size_px: np.ndarray  # (N,) float64: OpenCV's keypoint diameter (2σ of the feature's scale)
    width_px: int
    height_px: int

    def __len__(self) -> int:
        return len(self.xy_px)


def _grey(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise InputError(f"expected an 8-bit image, found dtype {image.dtype}")
    if image.ndim == 3 and image.shape[2] in (3, 4):
        import cv2

        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if image.ndim != 2:
        raise InputError(f"expected a grey (H, W) or colour (H, W, 3) image, found shape {image.shape}")
    return image


def extract_features(image: np.ndarray, *, max_detected: int = 0, strength: str = "harris") -> ImageFeatures:
    """SIFT on the grey image (a BGR image is converted); `max_detected` > 0 keeps OpenCV's strongest that many."""
    import cv2

    grey = _grey(image)
    h, w = grey.shape
    if w + PX_OFFSET > _PX_MAX_CODE / PX_SCALE or h + PX_OFFSET > _PX_MAX_CODE / PX_SCALE:
        raise InputError(f"image of {w}×{h} px is larger than the digest's pixel code range "
                         f"({_PX_MAX_CODE / PX_SCALE - PX_OFFSET:.0f} px)")
    keypoints, desc = cv2.SIFT_create(nfeatures=max(0, int(max_detected))).detectAndCompute(grey, None)
    n = len(keypoints)
    xy = np.array([k.pt for k in keypoints], dtype=np.float64).reshape(n, 2)
    size = np.array([k.size for k in keypoints], dtype=np.float64)
    response = np.array([k.response for k in keypoints], dtype=np.float64)
    desc = np.zeros((0, DESCRIPTOR_DIM), np.float32) if desc is None else desc.astype(np.float32)
    if strength == "harris":
        s = gradient_strength(grey, xy, size / 2.0)
    elif strength == "response":
        s = response
    else:
        raise InputError(f"strength must be 'harris' or 'response', found {strength!r}")
    return ImageFeatures(xy, desc, s, size, w, h)


def gradient_strength(grey: np.ndarray, xy_px: np.ndarray, sigma_px: np.ndarray) -> np.ndarray:
    """Brown et al.'s corner strength det(H)/tr(H) of the gradient second-moment matrix H at each point's scale:
    derivative scale σ, integration scale 1.5 σ, derivatives scale-normalised (σ ∂) so strengths compare across
    scales. Computed on a pyramid with half-octave steps; each point takes the level nearest its σ."""
    import cv2

    n = len(xy_px)
    out = np.zeros(n)
    if n == 0:
        return out
    sigma_px = np.maximum(np.asarray(sigma_px, float), 1.0)
    level = np.round(2.0 * np.log2(sigma_px)).astype(int)  # σ ≈ 2^(level/2)
    img = grey.astype(np.float32) / 255.0
    octave = 0
    for lv in range(int(level.max()) + 1):
        want = level == lv
        if lv // 2 > octave:  # next octave: halve the image, so the filters stay small
            img = cv2.pyrDown(img)
            octave += 1
        if not want.any():
            continue
        s_rel = 2.0 ** ((lv - 2 * octave) / 2.0)  # σ in this octave's pixels: 1 or √2
        d = cv2.GaussianBlur(img, (0, 0), s_rel)
        ix = cv2.Sobel(d, cv2.CV_32F, 1, 0, ksize=1, scale=0.5 * s_rel)
        iy = cv2.Sobel(d, cv2.CV_32F, 0, 1, ksize=1, scale=0.5 * s_rel)
        hxx = cv2.GaussianBlur(ix * ix, (0, 0), 1.5 * s_rel)
        hyy = cv2.GaussianBlur(iy * iy, (0, 0), 1.5 * s_rel)
        hxy = cv2.GaussianBlur(ix * iy, (0, 0), 1.5 * s_rel)
        hm = (hxx * hyy - hxy * hxy) / np.maximum(hxx + hyy, 1e-12)
        f = 2.0 ** -octave
        # pixel centres at integers at every level: pyrDown maps x to x/2 (approximately, a fraction of a pixel)
        u = np.clip(np.round(xy_px[want, 0] * f).astype(int), 0, hm.shape[1] - 1)
        v = np.clip(np.round(xy_px[want, 1] * f).astype(int), 0, hm.shape[0] - 1)
        out[want] = hm[v, u]
    return out


# --------------------------------------------------------------------------------------------
# Selection: the paper's k-d tree
# --------------------------------------------------------------------------------------------
def kd_cells(xy_px: np.ndarray, n_cells: int) -> np.ndarray:
    """Cell label (0..c−1) of each point under a 2-D k-d tree of c cells: each node splits its points at the
    median (for c a power of two; at the ⌊c/2⌋/c quantile otherwise) of the axis with the larger variance."""
    xy_px = np.asarray(xy_px, float)
    label = np.zeros(len(xy_px), dtype=np.intp)
    next_label = 0

    def split(idx: np.ndarray, c: int) -> None:
        nonlocal next_label
        if c == 1 or len(idx) == 0:
            label[idx] = next_label
            next_label += c  # an empty node still owns its c labels, so labels stay 0..c−1
            return
        c_left = c // 2
        pts = xy_px[idx]
        axis = int(np.argmax(pts.var(axis=0))) if len(idx) > 1 else 0
        order = idx[np.argsort(pts[:, axis], kind="stable")]
        cut = round(len(idx) * c_left / c)
        split(order[:cut], c_left)
        split(order[cut:], c - c_left)

    split(np.arange(len(xy_px)), int(n_cells))
    return label


def _unique_positions(features: ImageFeatures) -> np.ndarray:
    """Indices of one feature per distinct position (SIFT's orientation twins): the strongest, then the first."""
    if len(features) == 0:
        return np.zeros(0, dtype=np.intp)
    order = np.lexsort((np.arange(len(features)), -features.strength))
    _, first = np.unique(features.xy_px[order], axis=0, return_index=True)
    return np.sort(order[first])


def kd_select(features: ImageFeatures, n_features: int, n_cells: int) -> tuple[np.ndarray, np.ndarray]:
    """The digest's features: (indices into `features`, their k-d cell labels), strongest first within each
    cell, cells in order, then the top-up (module docstring, step 2). Exactly min(M, distinct positions)."""
    cand = _unique_positions(features)
    cells = kd_cells(features.xy_px[cand], n_cells)
    per_cell = n_features // n_cells
    chosen: list[np.ndarray] = []
    for c in range(n_cells):
        members = cand[cells == c]
        chosen.append(members[np.argsort(-features.strength[members], kind="stable")[:per_cell]])
    picked = np.concatenate(chosen) if chosen else np.zeros(0, np.intp)
    rest = np.setdiff1d(cand, picked)
    rest = rest[np.argsort(-features.strength[rest], kind="stable")][: max(0, n_features - len(picked))]
    idx = np.concatenate([picked, rest]).astype(np.intp)
    cell_of = np.empty(len(features), dtype=np.intp)
    cell_of[cand] = cells
    return idx, cell_of[idx]


def pca_basis(descriptors: np.ndarray, n_dims: int) -> tuple[np.ndarray, np.ndarray]:
    """(v̄ (128,), Q (128, K)) of the descriptors: their mean and top-K principal directions (orthonormal columns,
    variance descending, each column's largest-magnitude entry positive so the basis is reproducible)."""
    d = np.asarray(descriptors, dtype=np.float64).reshape(-1, DESCRIPTOR_DIM)
    if len(d) == 0:
        return np.zeros(DESCRIPTOR_DIM), np.eye(DESCRIPTOR_DIM)[:, :n_dims]
    mean = d.mean(axis=0)
    centred = d - mean
    _, vecs = np.linalg.eigh(centred.T @ centred)  # ascending; a 128×128 problem, cheaper than an SVD of N×128
    Q = vecs[:, ::-1][:, :n_dims]
    flip = np.sign(Q[np.argmax(np.abs(Q), axis=0), np.arange(n_dims)])
    return mean, Q * flip


# --------------------------------------------------------------------------------------------
# The wire message
# --------------------------------------------------------------------------------------------
_HEAD = struct.Struct("<HHHIHB")  # sender, width, height, n_detected, M, K


def digest_length_bytes(n_features: int, n_dims: int) -> int:
    """L in bytes (wire header included) of a digest of M features and K components: 143 + 132 K + M (K + 4)."""
    return (HEADER_BYTES + _HEAD.size + DESCRIPTOR_DIM + DESCRIPTOR_DIM * n_dims + 2 * n_dims + 2 * n_dims
            + n_features * n_dims + 4 * n_features)


def _scale_f16(a: np.ndarray) -> np.ndarray:
    """Per-column float16 scales s with |a| ≤ 127 s (rounded up, so no code saturates)."""
    s = (np.abs(a).max(axis=0) if len(a) else np.zeros(a.shape[1])) / 127.0
    s16 = s.astype(np.float16)
    low = s16.astype(np.float64) < s
    s16[low] = np.nextafter(s16[low], np.float16(np.inf))
    return s16


def _codes_i8(a: np.ndarray, s16: np.ndarray) -> np.ndarray:
    s = s16.astype(np.float64)
    q = np.divide(a, s, out=np.zeros_like(a, dtype=np.float64), where=s > 0)
    return np.clip(np.round(q), -127, 127).astype(np.int8)


def _frozen(a: np.ndarray, dtype, shape: tuple[int, ...], what: str) -> np.ndarray:
    a = np.asarray(a)
    if a.dtype != dtype or a.shape != shape:
        raise WireError(f"FeatureDigestMsg.{what} must be {np.dtype(dtype).name} of shape {shape}, "
                        f"found {a.dtype} {a.shape}")
    a = a.copy()
    a.setflags(write=False)
    return a


@register
@dataclass(frozen=True, eq=False)
class FeatureDigestMsg:
    """A camera's feature digest {v̄, Q, p_1..p_M, (x, y)_1..M} (paper 001 Eq. (1)) in its quantised wire form.

    Body: sender u16, width u16, height u16 (px), n_detected u32 (N, the SIFT features the PCA saw), M u16, K u8,
    v̄ 128 × u8, Q's K float16 scales then Q as K rows (one per component) of 128 int8, p's K float16 scales then
    M rows of K int8, then M × (x u16, y u16) pixel codes. `build_digest` makes one from an image's features."""

    TYPE_ID: ClassVar[int] = 0x50

    sender: int
    width_px: int
    height_px: int
    n_detected: int
    mean_u8: np.ndarray  # (128,) uint8: v̄
    basis_scale: np.ndarray  # (K,) float16
    basis_i8: np.ndarray  # (K, 128) int8: Qᵀ = basis_i8 · basis_scale[:, None]
    coeff_scale: np.ndarray  # (K,) float16
    coeff_i8: np.ndarray  # (M, K) int8: p_j = coeff_i8[j] · coeff_scale
    xy_code: np.ndarray  # (M, 2) uint16: wire pixel codes

    def __post_init__(self) -> None:
        k = int(np.shape(self.basis_scale)[0]) if np.ndim(self.basis_scale) == 1 else -1
        m = int(np.shape(self.coeff_i8)[0]) if np.ndim(self.coeff_i8) == 2 else -1
        if not 1 <= k <= DESCRIPTOR_DIM or not 0 <= m <= 0xFFFF:
            raise WireError(f"FeatureDigestMsg needs 1..128 components and ≤ 65535 features, found K={k}, M={m}")
        for name, hi in (("sender", 0xFFFF), ("width_px", 0xFFFF), ("height_px", 0xFFFF), ("n_detected", 2**32 - 1)):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or not 0 <= v <= hi:
                raise WireError(f"FeatureDigestMsg.{name} must be an integer in 0..{hi}, found {v!r}")
        if m > self.n_detected:
            raise WireError(f"FeatureDigestMsg carries {m} features but says only {self.n_detected} were detected")
        for name, dtype, shape in (("mean_u8", np.uint8, (DESCRIPTOR_DIM,)), ("basis_scale", np.float16, (k,)),
                                   ("basis_i8", np.int8, (k, DESCRIPTOR_DIM)), ("coeff_scale", np.float16, (k,)),
                                   ("coeff_i8", np.int8, (m, k)), ("xy_code", np.uint16, (m, 2))):
            object.__setattr__(self, name, _frozen(getattr(self, name), dtype, shape, name))
        for name in ("basis_scale", "coeff_scale"):
            s = getattr(self, name).astype(np.float64)
            if not (np.isfinite(s).all() and (s >= 0).all()):
                raise WireError(f"FeatureDigestMsg.{name} must hold finite, non-negative scales")

    # -- sizes ---------------------------------------------------------------------------------
    @property
    def n_features(self) -> int:
        return int(self.coeff_i8.shape[0])

    @property
    def n_dims(self) -> int:
        return int(self.basis_scale.shape[0])

    @property
    def size_bits(self) -> int:
        return 8 * digest_length_bytes(self.n_features, self.n_dims)

    # -- decoded values ------------------------------------------------------------------------
    @property
    def mean(self) -> np.ndarray:
        """v̄ (128,) float64."""
        return self.mean_u8.astype(np.float64)

    @property
    def basis(self) -> np.ndarray:
        """Q (128, K) float64 (orthonormal up to quantisation)."""
        return (self.basis_i8.astype(np.float64) * self.basis_scale.astype(np.float64)[:, None]).T

    @property
    def coeffs(self) -> np.ndarray:
        """p (M, K) float64."""
        return self.coeff_i8.astype(np.float64) * self.coeff_scale.astype(np.float64)

    @property
    def xy_px(self) -> np.ndarray:
        """(M, 2) float64 positions in the sender's image."""
        return self.xy_code.astype(np.float64) / PX_SCALE - PX_OFFSET

    def descriptors(self) -> np.ndarray:
        """The approximate descriptors v̂_j = v̄ + Q p_j, (M, 128) float64."""
        return self.mean + self.coeffs @ self.basis.T

    # -- wire ----------------------------------------------------------------------------------
    def pack_body(self) -> bytes:
        head = _HEAD.pack(self.sender, self.width_px, self.height_px, self.n_detected, self.n_features, self.n_dims)
        return b"".join((head, self.mean_u8.tobytes(), self.basis_scale.astype("<f2").tobytes(),
                         self.basis_i8.tobytes(), self.coeff_scale.astype("<f2").tobytes(), self.coeff_i8.tobytes(),
                         self.xy_code.astype("<u2").tobytes()))

    @classmethod
    def unpack_body(cls, body: bytes) -> FeatureDigestMsg:
        if len(body) < _HEAD.size:
            raise WireError(f"FeatureDigestMsg body must be at least {_HEAD.size} bytes, found {len(body)}")
        sender, width, height, n_detected, m, k = _HEAD.unpack_from(body)
        if not 1 <= k <= DESCRIPTOR_DIM:
            raise WireError(f"FeatureDigestMsg: K must be in 1..{DESCRIPTOR_DIM}, found {k}")
        want = digest_length_bytes(m, k) - HEADER_BYTES
        if len(body) != want:
            raise WireError(f"FeatureDigestMsg with M={m}, K={k} must be {want} bytes, found {len(body)}")
        o = _HEAD.size

        def take(dtype: str, count: int) -> np.ndarray:
            nonlocal o
            a = np.frombuffer(body, dtype=dtype, count=count, offset=o)
            o += a.nbytes
            return a

        mean = take("u1", DESCRIPTOR_DIM)
        b_scale = take("<f2", k).astype(np.float16)
        b_i8 = take("i1", k * DESCRIPTOR_DIM).reshape(k, DESCRIPTOR_DIM)
        c_scale = take("<f2", k).astype(np.float16)
        c_i8 = take("i1", m * k).reshape(m, k)
        xy = take("<u2", 2 * m).reshape(m, 2).astype(np.uint16)
        return cls(sender, width, height, n_detected, mean, b_scale, b_i8, c_scale, c_i8, xy)


def build_digest(features: ImageFeatures, options: DigestOptions | None = None, *, sender: int = 0
                 ) -> FeatureDigestMsg:
    """The digest of an image's features: k-d selection, PCA over all N descriptors, quantisation (module doc)."""
    options = options or DigestOptions()
    idx, _ = kd_select(features, options.n_features, options.n_cells)
    mean, Q = pca_basis(features.descriptors, options.n_dims)
    mean_u8 = np.clip(np.round(mean), 0, 255).astype(np.uint8)
    b_scale = _scale_f16(Q)
    b_i8 = _codes_i8(Q, b_scale).T.copy()
    Qq = (b_i8.astype(np.float64) * b_scale.astype(np.float64)[:, None]).T
    # coefficients against the quantised mean and basis the receiver decodes with
    p = (features.descriptors[idx].astype(np.float64) - mean_u8) @ Qq
    c_scale = _scale_f16(p) if len(idx) else np.zeros(options.n_dims, np.float16)
    c_i8 = _codes_i8(p, c_scale)
    xy_code = np.round((features.xy_px[idx] + PX_OFFSET) * PX_SCALE)
    if len(idx) and not ((xy_code >= 0).all() and (xy_code <= _PX_MAX_CODE).all()):
        raise InputError("a feature lies outside the wire's pixel range")
    return FeatureDigestMsg(int(sender), int(features.width_px), int(features.height_px), len(features), mean_u8,
                            b_scale, b_i8, c_scale, c_i8, xy_code.astype(np.uint16).reshape(-1, 2))


def digest_image(image: np.ndarray, options: DigestOptions | None = None, *, sender: int = 0) -> FeatureDigestMsg:
    """extract_features + build_digest."""
    options = options or DigestOptions()
    feats = extract_features(image, max_detected=options.max_detected, strength=options.strength)
    return build_digest(feats, options, sender=sender)


__all__ = [
    "DESCRIPTOR_DIM", "DigestOptions", "FeatureDigestMsg", "ImageFeatures", "build_digest", "digest_image",
    "digest_length_bytes", "extract_features", "gradient_strength", "kd_cells", "kd_select", "pca_basis",
]
