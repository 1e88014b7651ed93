"""The PyTorch anchor of the benchmark suite: the same architectures as ctin-exp's burn models
(src/model/*.rs), at the same widths, trained with the same step (Adam, MSE, dropout as in
ctin-exp), timed the same way. Written for this suite from the layer lists in src/model/; it is
what a PyTorch user would write for these networks (nn.MultiheadAttention, nn.LSTM, nn.Conv1d).

    target/bench-venv/bin/python tests/bench/reference/models.py --model ctin --preset cpu --threads 1

prints one JSON object: parameters, training and inference windows per second, the step time,
and the process's peak resident memory. `--peak-gflops` prints the sgemm rate instead.
"""

import argparse
import json
import math
import resource
import time

import torch
from torch import nn
import torch.nn.functional as F

CHANNELS = 6


def same_conv(cin, cout, kernel, groups=1, bias=True):
    return nn.Conv1d(cin, cout, kernel, padding=kernel // 2, groups=groups, bias=bias)


# --- CTIN's attention modules (src/model/attention.rs) ------------------------------------


class LocalAttention(nn.Module):
    """CoTNet-style local self-attention in 1-D: static context from a grouped k-wide conv,
    weights over each sample's k neighbours from [C1, X] (the paper's ReLU, or a softmax over
    the neighbours: R-ResNet-Atts), fusion of C1 and C2."""

    def __init__(self, c, kernel=3, groups=4, softmax_weights=False):
        super().__init__()
        self.softmax_weights = softmax_weights
        hidden = max(c // 2, 1)
        self.kernel, self.groups = kernel, groups
        self.key = same_conv(c, c, kernel, groups)
        self.key_bn = nn.BatchNorm1d(c)
        self.value = same_conv(c, c, 1)
        self.value_bn = nn.BatchNorm1d(c)
        self.weight1 = same_conv(2 * c, hidden, 1)
        self.weight_bn = nn.BatchNorm1d(hidden)
        self.weight2 = same_conv(hidden, kernel * groups, 1)
        self.fuse1 = nn.Linear(c, hidden)
        self.fuse2 = nn.Linear(hidden, 2 * c)

    def forward(self, x):
        b, c, w = x.shape
        k, g = self.kernel, self.groups
        static = F.relu(self.key_bn(self.key(x)))
        value = self.value_bn(self.value(x))
        weights = F.relu(self.weight_bn(self.weight1(torch.cat([static, x], 1))))
        weights = self.weight2(weights).reshape(b, g, k, w)
        weights = torch.softmax(weights, 2) if self.softmax_weights else F.relu(weights)
        padded = F.pad(value, (k // 2, k // 2))
        dynamic = torch.zeros(b, g, c // g, w)
        for i in range(k):
            neighbour = padded[:, :, i : i + w].reshape(b, g, c // g, w)
            dynamic = dynamic + neighbour * weights[:, :, i : i + 1, :]
        dynamic = dynamic.reshape(b, c, w)
        pooled = (static + dynamic).mean(2)
        branch = torch.softmax(self.fuse2(F.relu(self.fuse1(pooled))).reshape(b, 2, c, 1), 1)
        return static * branch[:, 0] + dynamic * branch[:, 1]


class GlobalAttention(nn.Module):
    """Multi-head self-attention over the window, Q, K, V from 1x1 convolutions."""

    def __init__(self, c, heads):
        super().__init__()
        self.heads = heads
        self.query = same_conv(c, c, 1)
        self.key = same_conv(c, c, 1)
        self.value = same_conv(c, c, 1)

    def forward(self, x):
        b, c, w = x.shape
        h = self.heads

        def split(t):
            return t.reshape(b, h, c // h, w).transpose(2, 3)

        q, k, v = split(self.query(x)), split(self.key(x)), split(self.value(x))
        scores = q @ k.transpose(2, 3) / math.sqrt(c // h)
        return (torch.softmax(scores, 3) @ v).transpose(2, 3).reshape(b, c, w)


# --- CTIN (src/model/ctin.rs) --------------------------------------------------------------


class Bottleneck(nn.Module):
    def __init__(self, d, c, heads, attention):
        super().__init__()
        self.reduce = same_conv(d, c, 1)
        self.bn1 = nn.BatchNorm1d(c)
        if attention:
            self.local, self.glob = LocalAttention(c), GlobalAttention(c, heads)
        else:
            self.local, self.glob = same_conv(c, c, 3), same_conv(c, c, 3)
        self.bn2 = nn.BatchNorm1d(c)
        self.expand = same_conv(c, d, 1)
        self.bn3 = nn.BatchNorm1d(d)

    def forward(self, x):
        out = F.relu(self.bn1(self.reduce(x)))
        out = F.relu(self.bn2(self.local(out)))
        out = self.bn3(self.expand(self.glob(out)))
        return F.relu(out + x)


class DecoderLayer(nn.Module):
    def __init__(self, d, heads, feed_forward, p):
        super().__init__()
        self.self_attention = nn.MultiheadAttention(d, heads, dropout=0.0, batch_first=True)
        self.cross_attention = nn.MultiheadAttention(d, heads, dropout=0.0, batch_first=True)
        self.ff_in = nn.Linear(d, feed_forward)
        self.ff_out = nn.Linear(feed_forward, d)
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.p = p

    def forward(self, x, memory, mask):
        attended = self.self_attention(x, x, x, attn_mask=mask, need_weights=False)[0]
        x = self.norm1(x + F.dropout(attended, self.p, self.training))
        crossed = self.cross_attention(x, memory, memory, need_weights=False)[0]
        x = self.norm2(x + F.dropout(crossed, self.p, self.training))
        fed = self.ff_out(F.relu(self.ff_in(x)))
        return self.norm3(x + F.dropout(fed, self.p, self.training))


class Ctin(nn.Module):
    PRESETS = {"paper": (64, 8, 512, 4), "cpu": (32, 4, 128, 2), "tiny": (16, 2, 32, 1)}

    def __init__(self, preset, window=200, attention=True):
        super().__init__()
        d, heads, feed_forward, layers = self.PRESETS[preset]
        self.embed_conv = same_conv(CHANNELS, d, 3)
        self.embed_bn = nn.BatchNorm1d(d)
        self.embed_linear = nn.Linear(d, d)
        self.encoder = nn.ModuleList([Bottleneck(d, d, heads, attention)])
        # The BiLSTM reads the IMU window (the paper), beside the spatial embedding.
        self.temporal = nn.LSTM(CHANNELS, d // 2, batch_first=True, bidirectional=True)
        self.positions = nn.Parameter(torch.randn(window, d) * 0.02)
        self.decoder = nn.ModuleList([DecoderLayer(d, heads, feed_forward, 0.05) for _ in range(layers)])
        self.velocity_norm, self.velocity = nn.LayerNorm(d), nn.Linear(d, 2)
        self.sigma_norm, self.sigma = nn.LayerNorm(d), nn.Linear(d, 2)
        self.loss_log_variances = nn.Parameter(torch.zeros(2))
        self.encoder_dropout = 0.5

    def forward(self, x):
        w = x.shape[2]
        embedded = self.embed_bn(self.embed_conv(x))
        embedded = self.embed_linear(embedded.transpose(1, 2)).transpose(1, 2)
        memory = embedded
        for block in self.encoder:
            memory = F.dropout(block(memory), self.encoder_dropout, self.training)
        memory = memory.transpose(1, 2)
        temporal, _ = self.temporal(x.transpose(1, 2))
        x = temporal + self.positions[:w]
        mask = torch.triu(torch.ones(w, w, dtype=torch.bool), 1)
        for layer in self.decoder:
            x = layer(x, memory, mask)
        velocity = self.velocity(self.velocity_norm(x)).transpose(1, 2)
        log_sigma = self.sigma(self.sigma_norm(x)).clamp_min(math.log(1e-3)).transpose(1, 2)
        return velocity, log_sigma


# --- RoNIN's baselines (src/model/resnet1d.rs, tcn.rs, lstm.rs) -----------------------------


def plain_conv(cin, cout, kernel, stride, pad):
    return nn.Conv1d(cin, cout, kernel, stride=stride, padding=pad, bias=False)


class BasicBlock(nn.Module):
    """RoNIN's basic block; with `attention` (R-ResNet-Atts) its second convolution is CTIN's
    local self-attention (softmax weights), batch norm + ReLU, then its global self-attention."""

    def __init__(self, cin, planes, stride, attention=False, heads=4, groups=4):
        super().__init__()
        self.conv1 = plain_conv(cin, planes, 3, stride, 1)
        self.bn1 = nn.BatchNorm1d(planes)
        if attention:
            self.conv2 = nn.Sequential(
                LocalAttention(planes, 3, groups, softmax_weights=True),
                nn.BatchNorm1d(planes),
                nn.ReLU(),
                GlobalAttention(planes, heads),
            )
        else:
            self.conv2 = plain_conv(planes, planes, 3, 1, 1)
        self.bn2 = nn.BatchNorm1d(planes)
        self.downsample = None
        if stride != 1 or cin != planes:
            self.downsample = nn.Sequential(plain_conv(cin, planes, 1, stride, 0), nn.BatchNorm1d(planes))

    def forward(self, x):
        identity = x if self.downsample is None else self.downsample(x)
        out = F.relu(self.bn1(self.conv1(x)))
        return F.relu(self.bn2(self.conv2(out)) + identity)


class ResNet1d(nn.Module):
    PRESETS = {"paper": (64, 128, 512), "cpu": (32, 64, 256), "tiny": (8, 16, 64)}

    def __init__(self, preset, window=200, attention=False):
        super().__init__()
        base, transform, fc = self.PRESETS[preset]
        self.input = nn.Sequential(plain_conv(CHANNELS, base, 7, 2, 3), nn.BatchNorm1d(base), nn.ReLU(),
                                   nn.MaxPool1d(3, 2, 1))
        blocks, cin = [], base
        for i in range(4):
            planes = base << i
            for b in range(2):
                blocks.append(BasicBlock(cin, planes, 2 if i > 0 and b == 0 else 1, attention))
                cin = planes
        self.blocks = nn.Sequential(*blocks)
        self.transform = nn.Sequential(plain_conv(cin, transform, 1, 1, 0), nn.BatchNorm1d(transform))
        length = window
        for kernel, stride, pad in [(7, 2, 3), (3, 2, 1), (3, 1, 1), (3, 2, 1), (3, 2, 1), (3, 2, 1)]:
            length = (length + 2 * pad - kernel) // stride + 1
        self.fc1, self.fc2, self.fc3 = nn.Linear(transform * length, fc), nn.Linear(fc, fc), nn.Linear(fc, 2)

    def forward(self, x):
        x = self.transform(self.blocks(self.input(x))).flatten(1)
        x = F.dropout(F.relu(self.fc1(x)), 0.5, self.training)
        x = F.dropout(F.relu(self.fc2(x)), 0.5, self.training)
        return self.fc3(x)


class TemporalBlock(nn.Module):
    """RoNIN's: two weight-normalised causal convolutions, each with a PReLU and dropout, and a
    residual connection followed by a third PReLU."""

    def __init__(self, cin, cout, kernel, dilation):
        super().__init__()
        self.pad = (kernel - 1) * dilation
        norm = nn.utils.parametrizations.weight_norm
        self.conv1 = norm(nn.Conv1d(cin, cout, kernel, dilation=dilation))
        self.conv2 = norm(nn.Conv1d(cout, cout, kernel, dilation=dilation))
        self.act1, self.act2, self.act_out = nn.PReLU(), nn.PReLU(), nn.PReLU()
        self.residual = nn.Conv1d(cin, cout, 1) if cin != cout else None

    def forward(self, x):
        out = F.dropout(self.act1(self.conv1(F.pad(x, (self.pad, 0)))), 0.2, self.training)
        out = F.dropout(self.act2(self.conv2(F.pad(out, (self.pad, 0)))), 0.2, self.training)
        return self.act_out(out + (x if self.residual is None else self.residual(x)))


class Tcn(nn.Module):
    # `paper`: RoNIN's widths x 1.94, Table 3's 2.03 M parameters (src/model/tcn.rs).
    PRESETS = {"paper": [62, 124, 248, 497, 140, 70], "cpu": [16, 32, 64, 64, 32, 16], "tiny": [8, 16, 16, 16, 8]}

    def __init__(self, preset):
        super().__init__()
        blocks, cin = [], CHANNELS
        for i, cout in enumerate(self.PRESETS[preset]):
            blocks.append(TemporalBlock(cin, cout, 3, 1 << i))
            cin = cout
        self.blocks = nn.Sequential(*blocks)
        self.head = nn.Linear(cin, 2)

    def forward(self, x):
        hidden = F.dropout(self.blocks(x), 0.2, self.training)
        return self.head(hidden.transpose(1, 2)).transpose(1, 2)


class Lstm(nn.Module):
    PRESETS = {"paper": (100, 3), "cpu": (64, 2), "tiny": (16, 1)}

    def __init__(self, preset):
        super().__init__()
        hidden, layers = self.PRESETS[preset]
        self.lstm = nn.LSTM(CHANNELS, hidden, layers, batch_first=True)
        self.linear1, self.linear2 = nn.Linear(hidden, 10), nn.Linear(10, 2)

    def forward(self, x):
        return self.linear2(self.linear1(self.lstm(x.transpose(1, 2))[0])).transpose(1, 2)


def build(model, preset, window=200):
    if model == "ctin":
        return Ctin(preset, window)
    if model == "ctin_conv":
        return Ctin(preset, window, attention=False)
    if model == "r_resnet":
        return ResNet1d(preset, window)
    if model == "r_resnet_atts":
        return ResNet1d(preset, window, attention=True)
    if model == "r_tcn":
        return Tcn(preset)
    if model == "r_lstm":
        return Lstm(preset)
    raise SystemExit(f"unknown model {model}")


# --- Timing (the same rule as src/train/throughput.rs) -------------------------------------


def time_steps(step, warmup=2, min_steps=3, max_steps=30, measure_for=4.0):
    """Seconds per step: two warm-up steps, then the median of at least three timed ones, more
    while under 4 s (ctin-exp's Timing::THOROUGH)."""
    for _ in range(warmup):
        step()
    started, times = time.perf_counter(), []
    while len(times) < min_steps or (time.perf_counter() - started < measure_for and len(times) < max_steps):
        t = time.perf_counter()
        step()
        times.append(time.perf_counter() - t)
    times.sort()
    return times[len(times) // 2]


def peak_rss_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# The suite's quick mode (`cargo bench --bench suite -- --quick`): fewer timed steps.
QUICK = {"warmup": 2, "min_steps": 3, "max_steps": 10, "measure_for": 1.5}


def measure(model_name, preset, threads, batch=64, window=200, inference_batch=256, quick=False):
    timing = QUICK if quick else {}
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    baseline_rss = peak_rss_mib()  # after `import torch`, before the network
    model = build(model_name, preset, window)
    params = sum(p.numel() for p in model.parameters() if p.requires_grad)
    optimizer = torch.optim.Adam(model.parameters(), lr=5e-4, betas=(0.9, 0.999), eps=1e-8, weight_decay=1e-6)
    per_window = model_name in ("r_resnet", "r_resnet_atts")

    def batch_of(size):
        x = torch.empty(size, CHANNELS, window).uniform_(-2, 2)
        y = torch.empty((size, 2) if per_window else (size, 2, window)).uniform_(-1.5, 1.5)
        return x, y

    def train_step():
        x, y = batch_of(batch)
        out = model(x)
        velocity = out[0] if isinstance(out, tuple) else out
        loss = F.mse_loss(velocity, y)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    model.train()
    train_s = time_steps(train_step, **timing)
    model.eval()

    def infer_step():
        x, _ = batch_of(inference_batch)
        with torch.no_grad():
            model(x)

    infer_s = time_steps(infer_step, **timing)
    return {
        "model": model_name,
        "preset": preset,
        "threads": threads,
        "params": params,
        "train_step_s": train_s,
        "train_windows_per_s": batch / train_s,
        "inference_windows_per_s": inference_batch / infer_s,
        "peak_rss_mib": peak_rss_mib(),
        "baseline_rss_mib": baseline_rss,
        "torch": torch.__version__,
    }


def peak_gflops(threads, n=2048):
    """sgemm rate, n x n, the machine's practical peak for float32 matrix multiplication."""
    torch.set_num_threads(threads)
    a, b = torch.randn(n, n), torch.randn(n, n)
    seconds = time_steps(lambda: a @ b)
    return {"threads": threads, "gflops": 2 * n**3 / seconds / 1e9, "torch": torch.__version__}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", choices=["ctin", "ctin_conv", "r_resnet", "r_resnet_atts", "r_tcn", "r_lstm"])
    parser.add_argument("--quick", action="store_true", help="fewer timed steps (the suite's --quick)")
    parser.add_argument("--preset", choices=["tiny", "cpu", "paper"], default="cpu")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--window", type=int, default=200)
    parser.add_argument("--peak-gflops", action="store_true")
    args = parser.parse_args()
    if args.peak_gflops:
        print(json.dumps(peak_gflops(args.threads)))
    else:
        print(json.dumps(measure(args.model, args.preset, args.threads, args.batch, args.window, quick=args.quick)))


if __name__ == "__main__":
    main()
