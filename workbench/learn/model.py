"""The learned model (issue 24, item 2): a small neural network written in numpy, as the paper
proposes ("neural networks, trained to deliver the results the offline optimization would
have"), and a linear model as the simpler baseline (the same code with no hidden layer).

Why numpy and not scikit-learn or PyTorch: the network is small (two hidden layers of 64 tanh
units over the 31 features of the 5-gear wagon: about 7,000 weights), it trains on a few 10,000 rows in seconds on a CPU
with Adam, and its decision is three matrix products: about 10 us in numpy for one row, inside
the 50 us the issue allows, with nothing to install beside the core (the ``learn`` extra adds
gymnasium for the environment only). A library would add a dependency of hundreds of MB and a
file format of its own for no gain at this size.

One network, three heads, trained together on :class:`~workbench.learn.dataset.Dataset`:

* the DP's slot (gear and engine flag): softmax over 2 (G + 1) classes, cross-entropy;
* the DP's split of its mode's window (where the mode's torque is a choice): squared error;
* the DP's price of charge (where the decision shows it), over the training rows' median:
  squared error.

:meth:`Model.save` writes one ``.npz`` file: the weights, and a JSON header with
``MODEL_FORMAT``, the kind, the feature definition (:func:`~workbench.learn.features.feature_definition`),
the vehicle's fingerprint and name, the settings the optima were solved with, the split
(training and held-out cycles by their numbers) and the training's figures. :func:`load` refuses
a file of another format or feature version; a policy refuses a vehicle or a step it was not
trained for.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..models.design import fingerprint
from .dataset import Dataset, Split
from .features import FEATURE_VERSION, PREVIEW_FEATURES, feature_definition

MODEL_FORMAT = 1
KINDS = {"network": (64, 64), "linear": ()}
#: the features a model reads by default: all but what the step before did (the engine flag and
#: the gear). With them the network copies the step before (the DP keeps its gear and engine flag
#: in 98 % of the steps) and rarely changes either in the loop; the ECMS the learned strategies
#: drive sees the step before anyway, through the pulse a start or a shift costs (TR.1-TR.5).
#: Measured on WLTC 3b, Artemis urban and HWFET (held out; the prior at 0.3 g): with them
#: +1.35 / +1.34 / +3.05 % against the DP, without them +0.89 / +1.84 / +1.05 %.
LEFT_OUT = ("engine ran the step before", "gear the step before / G")


class Model:
    """Weights and what they were trained for; :meth:`predict` for rows, :meth:`predict_row` for one."""

    def __init__(self, weights: list, mean: np.ndarray, scale: np.ndarray, header: dict):
        self.weights = [np.asarray(w, float) for w in weights]   # [W1, b1, W2, b2, ..., Wout, bout]
        names = header["features"]["names"]
        self.inputs = np.array([names.index(n) for n in header.get("inputs", names)], np.int64)  # the columns it reads
        self.mean, self.scale = np.asarray(mean, float), np.asarray(scale, float)
        self.header = header
        self.n_classes = int(header["n_classes"])
        self.costate_scale = float(header["costate_scale_g_per_soc"])
        self.split = Split.from_record(header["split"])
        self.kind = header["kind"]
        # the first layer with the normalisation folded in, for one row: x[inputs] @ W + b
        w0 = self.weights[0]
        self._w_row = w0 / self.scale[:, None]
        self._b_row = self.weights[1] - (self.mean / self.scale) @ w0

    @property
    def reads_route_ahead(self) -> bool:
        """Whether the model reads the route's grade ahead (:data:`~workbench.learn.features.PREVIEW_FEATURES`)."""
        names = self.header["features"]["names"]
        return any(names[k] in PREVIEW_FEATURES for k in self.inputs)

    # ------------------------------------------------------------------ inference
    def _forward(self, x: np.ndarray) -> np.ndarray:
        h = (x[..., self.inputs] - self.mean) / self.scale
        w = self.weights
        for k in range(0, len(w) - 2, 2):
            h = np.tanh(h @ w[k] + w[k + 1])
        return h @ w[-2] + w[-1]

    def predict(self, x: np.ndarray) -> dict:
        """``logits`` (N, classes), ``split`` (N,) in [-1, 1], ``costate_g_per_soc`` (N,) of feature rows (N, F)."""
        out = self._forward(np.atleast_2d(np.asarray(x, float)))
        C = self.n_classes
        return {"logits": out[:, :C], "split": np.tanh(out[:, C]), "costate_g_per_soc": out[:, C + 1] * self.costate_scale}

    def predict_row(self, x: np.ndarray) -> tuple[np.ndarray, float, float]:
        """One row: (logits, split, price of charge [g per unit of SoC])."""
        w = self.weights
        h = x[self.inputs] @ self._w_row + self._b_row
        if len(w) > 2:
            h = np.tanh(h)
            for k in range(2, len(w) - 2, 2):
                h = np.tanh(h @ w[k] + w[k + 1])
            out = h @ w[-2] + w[-1]
        else:
            out = h
        C = self.n_classes
        return out[:C], float(np.tanh(out[C])), float(out[C + 1]) * self.costate_scale

    # ------------------------------------------------------------------ checks
    def check_vehicle(self, vehicle, step_s: float, source: str = "model") -> None:
        """Refuse a vehicle or a step the model was not trained for."""
        h = self.header
        if fingerprint(vehicle, with_name=False) != h["vehicle_fingerprint"]:
            raise InputError(source, "vehicle", f"the model was trained for '{h['vehicle']}' (fingerprint "
                             f"{h['vehicle_fingerprint'][:12]}), not for '{vehicle.name}' (fingerprint "
                             f"{fingerprint(vehicle, with_name=False)[:12]}): train it on this vehicle's optima")
        want = feature_definition(vehicle, step_s)
        if want != h["features"]:
            diff = sorted(k for k in want if want[k] != h["features"].get(k))
            raise InputError(source, "features", f"the model's features differ in {diff}: trained with "
                             f"{ {k: h['features'].get(k) for k in diff} }, asked for { {k: want[k] for k in diff} }")

    # ------------------------------------------------------------------ the file
    def save(self, path) -> Path:
        """Write the model to ``path`` (``.npz``), atomically; an existing file is refused (nothing a user made is overwritten)."""
        from .npz import save_npz

        return save_npz(path, "model", self.header, {"mean": self.mean, "scale": self.scale,
                                                     **{f"w{k}": w for k, w in enumerate(self.weights)}})


def load(path) -> Model:
    """A model from its file; refused clearly where the file is not a model of this format."""
    from .npz import read_npz

    path = Path(path)

    def read(header, z):
        n = sum(1 for k in z.files if k.startswith("w"))
        return header, [z[f"w{k}"] for k in range(n)], z["mean"], z["scale"]

    header, weights, mean, scale = read_npz(path, "model", read)
    if header.get("format") != MODEL_FORMAT:
        raise InputError(path, "header 'format'", f"model format {header.get('format')!r}; this workbench reads "
                         f"format {MODEL_FORMAT}: train the model again")
    fv = header.get("features", {}).get("version")
    if fv != FEATURE_VERSION:
        raise InputError(path, "header 'features'", f"feature version {fv!r}; this workbench makes version "
                         f"{FEATURE_VERSION}: train the model again")
    return Model(weights, mean, scale, header)


def train(data: Dataset, kind: str = "network", epochs: int = 60, seed: int = 0, batch: int = 256,
          learning_rate: float = 3e-3, progress: bool = True, left_out=LEFT_OUT, choose: bool = True) -> Model:
    """Train a model of ``kind`` (``"network"``: 2 x 64 tanh; ``"linear"``) on a dataset, with
    Adam on minibatches, seeded (the same data and seed give the same weights); the features
    named in ``left_out`` are not read (:data:`LEFT_OUT`). With ``choose`` the learned prior's
    weight is chosen on the dataset's validation cycles
    (:func:`~workbench.learn.policies.choose_prior`) and written to the model's header."""
    from ..progress import bar, silenced

    if kind not in KINDS:
        raise InputError("train", "kind", f"{kind!r} is not a model kind; choose one of {sorted(KINDS)}")
    for name, value in (("epochs", epochs), ("batch", batch)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise InputError("train", name, f"{value!r} is not a whole number >= 1")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError("train", "seed", f"{seed!r} is not a seed (a whole number >= 0)")
    data.check()
    unknown = sorted(set(left_out) - set(data.feature_names))
    if unknown:
        raise InputError("train", "left_out", f"{unknown} are not features; the features are {data.feature_names}")
    x_all = np.asarray(data.features, float)
    # a feature that never varies in the training rows (the grade of flat cycles) is not read: its
    # weights would stay at their random start and put noise into every decision where it varies
    constant = {n for k, n in enumerate(data.feature_names) if np.ptp(x_all[:, k]) == 0.0}
    inputs = [n for n in data.feature_names if n not in left_out and n not in constant]
    rng = np.random.default_rng(seed)
    x = x_all[:, [data.feature_names.index(n) for n in inputs]]
    N, F = x.shape
    C = 2 * (data.n_gears + 1)
    y = np.asarray(data.slot_class, np.int64)
    split = np.asarray(data.split, float)
    has_split = np.isfinite(split)
    lam = np.asarray(data.costate_g_per_soc, float)
    has_lam = np.isfinite(lam)
    lam_scale = float(np.median(lam[has_lam])) if has_lam.any() else 1.0
    lam_n = np.where(has_lam, lam / lam_scale, 0.0)
    split_t = np.where(has_split, np.clip(split, -0.999, 0.999), 0.0)
    mean = x.mean(0)
    scale = x.std(0)
    scale = np.where(scale > 1e-9, scale, 1.0)
    xn = (x - mean) / scale
    sizes = [F, *KINDS[kind], C + 2]
    weights = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        weights += [rng.normal(0, 1 / np.sqrt(a), (a, b)), np.zeros(b)]
    m = [np.zeros_like(w) for w in weights]
    v = [np.zeros_like(w) for w in weights]
    b1, b2, k = 0.9, 0.999, 0
    history = []
    with (bar(epochs, f"training the {kind}", unit="epoch") if progress else silenced()) as shown:
        for epoch in range(epochs):
            order = rng.permutation(N)
            total = 0.0
            for start in range(0, N, batch):
                idx = order[start:start + batch]
                grads, loss = _gradients(weights, xn[idx], y[idx], split_t[idx], has_split[idx], lam_n[idx], has_lam[idx], C)
                total += loss * len(idx)
                k += 1
                lr = learning_rate * (0.1 ** (epoch / max(1, epochs)))
                for j, g in enumerate(grads):
                    m[j] = b1 * m[j] + (1 - b1) * g
                    v[j] = b2 * v[j] + (1 - b2) * g * g
                    weights[j] -= lr * (m[j] / (1 - b1 ** k)) / (np.sqrt(v[j] / (1 - b2 ** k)) + 1e-8)
            history.append(total / N)
            if shown is not None:
                shown.update()
    header = {"format": MODEL_FORMAT, "kind": kind, "hidden": list(KINDS[kind]), "n_classes": C,
              "features": feature_definition(data.vehicle, data.step_s), "inputs": inputs,
              "constant_in_training": sorted(constant), "vehicle": data.vehicle.name,
              "vehicle_fingerprint": fingerprint(data.vehicle, with_name=False),
              "settings": {"step_s": data.settings.step_s, "soc_min": data.settings.soc_min,
                           "soc_max": data.settings.soc_max, "transitions": data.settings.transitions},
              "split": data.cycles.record(), "costate_scale_g_per_soc": lam_scale, "rows": int(N), "epochs": epochs,
              "seed": seed, "loss_history": history}
    model = Model(weights, mean, scale, header)
    out = model.predict(x_all)
    header["training_accuracy_slot"] = float(np.mean(np.argmax(out["logits"], 1) == y))
    if choose:  # the learned prior's weight, chosen on the validation cycles (never on the held-out ones)
        from .policies import choose_prior

        header["prior_g"], header["validation_gap_percent"] = choose_prior(model, data)
        header["validation_cycles"] = [c.name for c, _ in data.validation]
    return model


def _gradients(w, x, y, split, has_split, lam, has_lam, C):
    """Backpropagation of the three heads' loss through the tanh layers."""
    acts = [x]
    h = x
    for k in range(0, len(w) - 2, 2):
        h = np.tanh(h @ w[k] + w[k + 1])
        acts.append(h)
    out = h @ w[-2] + w[-1]
    n = len(x)
    logits = out[:, :C] - out[:, :C].max(1, keepdims=True)
    p = np.exp(logits)
    p /= p.sum(1, keepdims=True)
    loss = -np.log(p[np.arange(n), y] + 1e-12).mean()
    d = np.zeros_like(out)
    d[:, :C] = p
    d[np.arange(n), y] -= 1.0
    d[:, :C] /= n
    s = np.tanh(out[:, C])
    e = np.where(has_split, s - split, 0.0)
    loss += float((e ** 2).sum() / n)
    d[:, C] = 2 * e * (1 - s ** 2) / n
    el = np.where(has_lam, out[:, C + 1] - lam, 0.0)
    loss += float((el ** 2).sum() / n)
    d[:, C + 1] = 2 * el / n
    grads = [None] * len(w)
    delta = d
    for k in range(len(w) - 2, -1, -2):
        a = acts[k // 2]
        grads[k] = a.T @ delta
        grads[k + 1] = delta.sum(0)
        if k > 0:
            delta = (delta @ w[k].T) * (1 - a ** 2)
    return grads, float(loss)
