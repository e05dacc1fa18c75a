"""The paper's two policy families as SRT configures them, in PyTorch.

- ACT (Zhao et al.): a ResNet-18 shared over the cameras, a transformer encoder over the
  feature tokens of every camera plus the CVAE latent token, a decoder with one learned query
  per chunk step, a linear head to the 20 action numbers. At inference the latent is zero
  (the CVAE encoder only trains), so the exported graph is images in, normalised chunk out.
- Diffusion Policy (Chi et al.): a ResNet-18 with GroupNorm and spatial softmax per camera
  image (shared weights) gives the global condition; a 1-D conditional UNet (FiLM) predicts
  the noise of a chunk at a diffusion step. The DDIM loop runs in the console (Rust); `ddim`
  below is the reference it is checked against.

The training issue reuses these definitions. Only torch is needed (no torchvision).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import nn
from torch.nn import functional as F

ACTION_DIM = 20


# ---------------------------------------------------------------------------------------------
# ResNet-18


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int, norm):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = norm(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = norm(cout)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), norm(cout))

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return F.relu(y + (x if self.down is None else self.down(x)))


class ResNet18(nn.Module):
    """ResNet-18 without its classifier: [B, 3, H, W] -> [B, widths[-1], H/32, W/32]."""

    def __init__(self, widths=(64, 128, 256, 512), group_norm: bool = False):
        super().__init__()
        if group_norm:
            norm = lambda c: nn.GroupNorm(max(1, c // 16), c)  # noqa: E731
        else:
            norm = nn.BatchNorm2d
        self.stem = nn.Sequential(
            nn.Conv2d(3, widths[0], 7, 2, 3, bias=False),
            norm(widths[0]),
            nn.ReLU(),
            nn.MaxPool2d(3, 2, 1),
        )
        layers = []
        cin = widths[0]
        for i, w in enumerate(widths):
            stride = 1 if i == 0 else 2
            layers += [BasicBlock(cin, w, stride, norm), BasicBlock(w, w, 1, norm)]
            cin = w
        self.layers = nn.Sequential(*layers)
        self.out_channels = widths[-1]

    def forward(self, x):
        return self.layers(self.stem(x))


# ---------------------------------------------------------------------------------------------
# ACT


@dataclass
class ActConfig:
    cameras: int = 4
    image_size: int = 224
    widths: tuple = (64, 128, 256, 512)
    hidden: int = 512
    encoder_layers: int = 4
    decoder_layers: int = 7
    feedforward: int = 3200
    heads: int = 8
    chunk: int = 100
    latent_dim: int = 32
    dropout: float = 0.1

    @staticmethod
    def paper() -> "ActConfig":
        return ActConfig()

    @staticmethod
    def tiny() -> "ActConfig":
        return ActConfig(widths=(8, 16, 32, 64), hidden=64, encoder_layers=1, decoder_layers=1,
                         feedforward=128, heads=4)


class Attention(nn.Module):
    """Multi-head attention written out (exports to plain MatMul/Softmax)."""

    def __init__(self, d: int, heads: int, dropout: float):
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(d, d)
        self.k = nn.Linear(d, d)
        self.v = nn.Linear(d, d)
        self.o = nn.Linear(d, d)
        self.drop = nn.Dropout(dropout)

    def forward(self, q, k, v):
        b, nq, d = q.shape
        nk = k.shape[1]
        h = self.heads
        q = self.q(q).reshape(b, nq, h, d // h).transpose(1, 2)
        k = self.k(k).reshape(b, nk, h, d // h).transpose(1, 2)
        v = self.v(v).reshape(b, nk, h, d // h).transpose(1, 2)
        a = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(d // h), dim=-1)
        y = (self.drop(a) @ v).transpose(1, 2).reshape(b, nq, d)
        return self.o(y)


class EncoderLayer(nn.Module):
    """DETR's post-norm layer: positions are added to queries and keys."""

    def __init__(self, d, heads, ffn, dropout):
        super().__init__()
        self.attn = Attention(d, heads, dropout)
        self.ff = nn.Sequential(nn.Linear(d, ffn), nn.ReLU(), nn.Dropout(dropout), nn.Linear(ffn, d))
        self.n1 = nn.LayerNorm(d)
        self.n2 = nn.LayerNorm(d)
        self.drop = nn.Dropout(dropout)

    def forward(self, x, pos):
        qk = x + pos
        x = self.n1(x + self.drop(self.attn(qk, qk, x)))
        return self.n2(x + self.drop(self.ff(x)))


class DecoderLayer(nn.Module):
    def __init__(self, d, heads, ffn, dropout):
        super().__init__()
        self.self_attn = Attention(d, heads, dropout)
        self.cross = Attention(d, heads, dropout)
        self.ff = nn.Sequential(nn.Linear(d, ffn), nn.ReLU(), nn.Dropout(dropout), nn.Linear(ffn, d))
        self.n1 = nn.LayerNorm(d)
        self.n2 = nn.LayerNorm(d)
        self.n3 = nn.LayerNorm(d)
        self.drop = nn.Dropout(dropout)

    def forward(self, t, query_pos, memory, pos):
        qk = t + query_pos
        t = self.n1(t + self.drop(self.self_attn(qk, qk, t)))
        t = self.n2(t + self.drop(self.cross(t + query_pos, memory + pos, memory)))
        return self.n3(t + self.drop(self.ff(t)))


# Per arm, the 6D rotation's entries (after position 3) and the identity's two columns.
ROTATION_ROWS = [arm * 10 + i for arm in range(2) for i in range(3, 9)]
IDENTITY_6D_ROWS = [arm * 10 + i for arm in range(2) for i in (3, 7)]


def init_action_head(head: nn.Linear, rotation_scale: float = 0.1) -> None:
    """Starts the head at the mean action: z-scored entries at 0, and the 6D rotation (not
    z-scored) at the identity with small variation. Training starts from a valid rotation,
    and an untrained network's chunks look like real ones to the decoder (near-orthonormal
    columns), so precision studies on it are meaningful."""
    with torch.no_grad():
        head.bias.zero_()
        head.bias[IDENTITY_6D_ROWS] = 1.0
        head.weight[ROTATION_ROWS] *= rotation_scale


def sine_positions(h: int, w: int, d: int) -> torch.Tensor:
    """DETR's 2-D sine position embedding, normalised: [h*w, d]."""
    half = d // 2
    y = torch.arange(1, h + 1, dtype=torch.float32)[:, None].expand(h, w) / h * 2 * math.pi
    x = torch.arange(1, w + 1, dtype=torch.float32)[None, :].expand(h, w) / w * 2 * math.pi
    dim_t = 10000 ** (2 * (torch.arange(half) // 2) / half)
    px = x[..., None] / dim_t
    py = y[..., None] / dim_t
    px = torch.stack((px[..., 0::2].sin(), px[..., 1::2].cos()), dim=-1).flatten(2)
    py = torch.stack((py[..., 0::2].sin(), py[..., 1::2].cos()), dim=-1).flatten(2)
    return torch.cat((py, px), dim=-1).reshape(h * w, d)


class ActPolicy(nn.Module):
    """ACT at inference: images [1, N, 3, H, W] (normalised) -> normalised chunk [1, C, 20]."""

    def __init__(self, cfg: ActConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.hidden
        self.backbone = ResNet18(cfg.widths)
        self.input_proj = nn.Conv2d(self.backbone.out_channels, d, 1)
        side = cfg.image_size // 32
        # Each camera's tokens get the same 2-D positions plus a learned camera embedding.
        self.register_buffer("positions", sine_positions(side, side, d), persistent=False)
        self.camera_embed = nn.Parameter(torch.zeros(cfg.cameras, d))
        self.latent_proj = nn.Linear(cfg.latent_dim, d)
        self.latent_pos = nn.Parameter(torch.zeros(1, d))
        self.encoder = nn.ModuleList(
            [EncoderLayer(d, cfg.heads, cfg.feedforward, cfg.dropout) for _ in range(cfg.encoder_layers)])
        self.decoder = nn.ModuleList(
            [DecoderLayer(d, cfg.heads, cfg.feedforward, cfg.dropout) for _ in range(cfg.decoder_layers)])
        self.decoder_norm = nn.LayerNorm(d)
        self.queries = nn.Parameter(torch.zeros(cfg.chunk, d))
        self.head = nn.Linear(d, ACTION_DIM)
        init_action_head(self.head)
        nn.init.normal_(self.camera_embed, std=0.02)
        nn.init.normal_(self.latent_pos, std=0.02)
        nn.init.normal_(self.queries, std=0.02)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        b, n = images.shape[:2]
        feats = self.input_proj(self.backbone(images.flatten(0, 1)))  # [b*n, d, s, s]
        d = feats.shape[1]
        tokens = feats.flatten(2).transpose(1, 2).reshape(b, n * feats.shape[2] * feats.shape[3], d)
        pos = (self.positions[None, :, :] + self.camera_embed[:n, None, :]).reshape(1, -1, d)
        latent = self.latent_proj(torch.zeros(b, 1, self.cfg.latent_dim, dtype=images.dtype))
        x = torch.cat((latent, tokens), dim=1)
        pos = torch.cat((self.latent_pos[None], pos), dim=1)
        for layer in self.encoder:
            x = layer(x, pos)
        t = torch.zeros(b, self.cfg.chunk, d, dtype=images.dtype)
        qpos = self.queries[None]
        for layer in self.decoder:
            t = layer(t, qpos, x, pos)
        return self.head(self.decoder_norm(t))


# ---------------------------------------------------------------------------------------------
# Diffusion Policy


@dataclass
class DiffusionConfig:
    cameras: int = 4
    image_size: int = 224
    widths: tuple = (64, 128, 256, 512)
    keypoints: int = 32
    chunk: int = 32
    down_dims: tuple = (256, 512, 1024)
    step_embed: int = 128
    kernel: int = 5
    groups: int = 8
    train_steps: int = 100

    @staticmethod
    def paper() -> "DiffusionConfig":
        return DiffusionConfig()

    @staticmethod
    def tiny() -> "DiffusionConfig":
        return DiffusionConfig(widths=(16, 16, 32, 64), keypoints=8, down_dims=(32, 64), step_embed=32)

    @property
    def cond_dim(self) -> int:
        return self.cameras * self.keypoints * 2


class SpatialSoftmax(nn.Module):
    """Expected 2-D position of each of `k` keypoint maps: [B, C, H, W] -> [B, 2k]."""

    def __init__(self, cin: int, k: int, h: int, w: int):
        super().__init__()
        self.conv = nn.Conv2d(cin, k, 1)
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
        self.register_buffer("grid", torch.stack((xs.flatten(), ys.flatten()), dim=1), persistent=False)

    def forward(self, x):
        f = self.conv(x).flatten(2)  # [B, k, HW]
        a = torch.softmax(f, dim=-1)
        return (a @ self.grid).flatten(1)


class DiffusionEncoder(nn.Module):
    """Images [1, N, 3, H, W] (normalised) -> global condition [1, N*2k]."""

    def __init__(self, cfg: DiffusionConfig):
        super().__init__()
        self.backbone = ResNet18(cfg.widths, group_norm=True)
        side = cfg.image_size // 32
        self.pool = SpatialSoftmax(self.backbone.out_channels, cfg.keypoints, side, side)

    def forward(self, images):
        b, n = images.shape[:2]
        kp = self.pool(self.backbone(images.flatten(0, 1)))
        return kp.reshape(b, -1)


def step_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    half = dim // 2
    freqs = torch.exp(-math.log(10000) * torch.arange(half, dtype=torch.float32) / (half - 1))
    a = t.to(torch.float32)[:, None] * freqs[None]
    return torch.cat((a.sin(), a.cos()), dim=-1)


class Conv1dBlock(nn.Module):
    def __init__(self, cin, cout, kernel, groups):
        super().__init__()
        self.block = nn.Sequential(nn.Conv1d(cin, cout, kernel, padding=kernel // 2), nn.GroupNorm(groups, cout), nn.Mish())

    def forward(self, x):
        return self.block(x)


class ResidualFiLM(nn.Module):
    def __init__(self, cin, cout, cond, kernel, groups):
        super().__init__()
        self.b1 = Conv1dBlock(cin, cout, kernel, groups)
        self.b2 = Conv1dBlock(cout, cout, kernel, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond, 2 * cout))
        self.skip = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()
        self.cout = cout

    def forward(self, x, cond):
        y = self.b1(x)
        scale, bias = self.film(cond)[:, :, None].chunk(2, dim=1)
        y = self.b2(scale * y + bias)
        return y + self.skip(x)


class ConditionalUnet1D(nn.Module):
    """(sample [1, T, 20], timestep [1] int64, global_cond [1, D]) -> predicted noise [1, T, 20]."""

    def __init__(self, cfg: DiffusionConfig):
        super().__init__()
        e = cfg.step_embed
        self.step_dim = e
        self.step_mlp = nn.Sequential(nn.Linear(e, 4 * e), nn.Mish(), nn.Linear(4 * e, e))
        cond = e + cfg.cond_dim
        dims = (ACTION_DIM,) + tuple(cfg.down_dims)
        k, g = cfg.kernel, cfg.groups
        self.downs = nn.ModuleList()
        for i in range(len(cfg.down_dims)):
            last = i == len(cfg.down_dims) - 1
            self.downs.append(nn.ModuleList([
                ResidualFiLM(dims[i], dims[i + 1], cond, k, g),
                ResidualFiLM(dims[i + 1], dims[i + 1], cond, k, g),
                nn.Conv1d(dims[i + 1], dims[i + 1], 3, 2, 1) if not last else nn.Identity(),
            ]))
        mid = cfg.down_dims[-1]
        self.mids = nn.ModuleList([ResidualFiLM(mid, mid, cond, k, g), ResidualFiLM(mid, mid, cond, k, g)])
        self.ups = nn.ModuleList()
        rev = list(reversed(cfg.down_dims))
        for i in range(len(rev) - 1):
            self.ups.append(nn.ModuleList([
                ResidualFiLM(rev[i] * 2, rev[i + 1], cond, k, g),
                ResidualFiLM(rev[i + 1], rev[i + 1], cond, k, g),
                nn.ConvTranspose1d(rev[i + 1], rev[i + 1], 4, 2, 1),
            ]))
        self.final = nn.Sequential(Conv1dBlock(cfg.down_dims[0], cfg.down_dims[0], k, g),
                                   nn.Conv1d(cfg.down_dims[0], ACTION_DIM, 1))

    def forward(self, sample, timestep, global_cond):
        x = sample.transpose(1, 2)
        cond = torch.cat((self.step_mlp(step_embedding(timestep, self.step_dim)), global_cond), dim=-1)
        skips = []
        for r1, r2, down in self.downs:
            x = r2(r1(x, cond), cond)
            skips.append(x)
            x = down(x)
        for m in self.mids:
            x = m(x, cond)
        for r1, r2, up in self.ups:
            x = torch.cat((x, skips.pop()), dim=1)
            x = up(r2(r1(x, cond), cond))
        return self.final(x).transpose(1, 2)


# ---------------------------------------------------------------------------------------------
# DDIM (the reference for the console's Rust loop; diffusers' DDIMScheduler with eta = 0,
# "leading" timestep spacing, steps_offset 0)


@dataclass
class Ddim:
    train_steps: int = 100
    beta_schedule: str = "squaredcos_cap_v2"
    beta_start: float = 1e-4
    beta_end: float = 0.02
    prediction: str = "epsilon"
    clip_sample: bool = True
    clip_range: float = 1.0
    set_alpha_to_one: bool = True
    alphas_cumprod: list = field(default_factory=list)

    def __post_init__(self):
        t = self.train_steps
        if self.beta_schedule == "linear":
            betas = [self.beta_start + (self.beta_end - self.beta_start) * i / (t - 1) for i in range(t)]
        else:
            ab = lambda s: math.cos((s + 0.008) / 1.008 * math.pi / 2) ** 2  # noqa: E731
            betas = [min(1 - ab((i + 1) / t) / ab(i / t), 0.999) for i in range(t)]
        acc, out = 1.0, []
        for b in betas:
            acc *= 1 - b
            out.append(acc)
        self.alphas_cumprod = out

    def timesteps(self, n: int) -> list[int]:
        ratio = self.train_steps // n
        return [i * ratio for i in range(n)][::-1]

    def step(self, out: torch.Tensor, t: int, sample: torch.Tensor, n: int) -> torch.Tensor:
        prev = t - self.train_steps // n
        a_t = self.alphas_cumprod[t]
        a_prev = self.alphas_cumprod[prev] if prev >= 0 else (1.0 if self.set_alpha_to_one else self.alphas_cumprod[0])
        b_t = 1 - a_t
        if self.prediction == "epsilon":
            x0 = (sample - math.sqrt(b_t) * out) / math.sqrt(a_t)
            eps = out
        else:
            x0 = out
            eps = (sample - math.sqrt(a_t) * x0) / math.sqrt(b_t)
        if self.clip_sample:
            x0 = x0.clamp(-self.clip_range, self.clip_range)
        return math.sqrt(a_prev) * x0 + math.sqrt(1 - a_prev) * eps


def ddim(unet: ConditionalUnet1D, sched: Ddim, global_cond: torch.Tensor, noise: torch.Tensor, n: int) -> torch.Tensor:
    """Denoises `noise` [1, T, 20] in `n` DDIM steps (in float64 arithmetic for the step)."""
    x = noise
    for t in sched.timesteps(n):
        eps = unet(x, torch.tensor([t], dtype=torch.int64), global_cond)
        x = sched.step(eps.double(), t, x.double(), n).float()
    return x
