"""The headline of a run: the audit's ISO/TS 15066 verdict, the worst contact and what the
counterfactual controllers would have done on the same run (pure computation on the metrics
and the audit document; rendered first by every per-run page).

The worst contact is the audit event that decides the verdict: a FAIL before an INCONCLUSIVE
before a PASS, then the largest peak force relative to the limit that applies to it. Each
source's row is that body part's strongest contact in the source (metrics.json
``sources.<s>.contacts``), so the recorded run and the replays are compared on the same part.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from dsec_replay.metrics.names import FORCE_KINDS, source_label

_SEVERITY = {"FAIL": 2, "INCONCLUSIVE": 1, "PASS": 0}


def _ratio(num: Any, den: Any) -> float | None:
    if isinstance(num, (int, float)) and isinstance(den, (int, float)) and den > 0:
        return float(num) / float(den)
    return None


def worst_event(events: Sequence[Mapping[str, Any]]) -> Mapping[str, Any] | None:
    """The audit event that decides the verdict (see the module docstring)."""
    if not events:
        return None

    def key(e: Mapping[str, Any]) -> tuple[int, float, float]:
        force = e.get("force") or {}
        r = _ratio(force.get("peak_n"), force.get("limit_n"))
        return (_SEVERITY.get(str(e.get("verdict")), 1), r if r is not None else -1.0, -float(e.get("start_s") or 0.0))

    return max(events, key=key)


def _part_contact(source: Mapping[str, Any], part: str) -> Mapping[str, Any] | None:
    contacts = [c for c in source.get("contacts") or [] if isinstance(c, Mapping) and c.get("body_part") == part]
    return max(contacts, key=lambda c: float(c.get("peak_force_n") or 0.0), default=None)


def _row(name: str, source: Mapping[str, Any], part: str | None, duration_s: float | None) -> dict[str, Any]:
    contact = _part_contact(source, part) if part else None
    until = source.get("simulated_until_s")
    row: dict[str, Any] = {
        "source": name,
        "label": source_label(name),
        "counterfactual": name != "recorded",
        "contact": contact is not None,
        "simulated_until_s": until,
        "past_recording_s": (float(until) - duration_s) if isinstance(until, (int, float)) and duration_s is not None
        and until > duration_s + 1e-9 else None,
    }
    if contact is None:
        row["note"] = f"no contact with {part}" if part else "no contact"
        return row
    limits = contact.get("limits") or {}
    peak = contact.get("peak_force_n")
    row.update({
        "pair": contact.get("pair"),
        "start_s": contact.get("start_s"),
        "bounces": contact.get("bounces"),
        "impact_speed_mps": contact.get("impact_speed_mps"),
        "peak_force_n": peak,
        "force_kind": contact.get("force_kind"),
        "predicted_impact_force_n": contact.get("predicted_impact_force_n"),
        "transferred_energy_j": contact.get("transferred_energy_j"),
        "energy_limit_j": limits.get("energy_limit_j"),
        "f_qs_n": limits.get("f_qs_n"),
        "f_t_n": limits.get("f_t_n"),
        "peak_over_f_qs": _ratio(peak, limits.get("f_qs_n")),
        "peak_over_f_t": _ratio(peak, limits.get("f_t_n")),
        "energy_over_limit": _ratio(contact.get("transferred_energy_j"), limits.get("energy_limit_j")),
    })  # fmt: skip
    return row


def _fmt(x: Any, spec: str) -> str:
    return "n/a" if not isinstance(x, (int, float)) else format(x, spec)


def _sentence(verdict: str, counts: Mapping[str, int], event: Mapping[str, Any] | None,
              rows: Sequence[Mapping[str, Any]], notes: Sequence[str]) -> str:  # fmt: skip
    n = sum(counts.values())
    if event is None:
        why = notes[0] if notes else "no contact"
        return f"{verdict}: {why}."
    force = event.get("force") or {}
    kind = force.get("kind")
    peak = force.get("peak_n")
    head = {
        "FAIL": f"{counts.get('FAIL', 0)} of {n} contact(s) outside the ISO/TS 15066 limits",
        "INCONCLUSIVE": f"{counts.get('INCONCLUSIVE', 0)} of {n} contact(s) could not be judged",
        "PASS": f"all {n} contact(s) within the ISO/TS 15066 limits",
    }.get(verdict, verdict)
    limit = force.get("limit_n")
    limit_name = "F_T" if (event.get("classification") or {}).get("kind") == "transient" else "F_QS"
    text = (f"{verdict}: {head}. The worst, {event.get('body_part')} ({event.get('body_region')}) touching "
            f"{event.get('robot_link')} from {_fmt(event.get('start_s'), '.3f')} s (within 5 mm), reached "
            f"{_fmt(peak, '.1f')} N ({kind or 'no force evidence'}) against {limit_name} {_fmt(limit, '.0f')} N "
            f"({(event.get('classification') or {}).get('kind')})")  # fmt: skip
    reasons = [*event.get("reasons", []), *event.get("also_inconclusive", [])]
    if verdict != "PASS" and reasons:
        text += f"; {reasons[0]}"
    alt = [f"{r['label']} {_fmt(r.get('peak_force_n'), '.1f')} N" if r["contact"] else f"{r['label']} no contact"
           for r in rows if r["counterfactual"] and r["source"] in ("bec", "dsec")]  # fmt: skip
    if alt:
        text += f". Replayed on the same run: {', '.join(alt)} (simulated)"
    return text + "."


def headline(metrics: Mapping[str, Any], audit: Mapping[str, Any], *, audit_link: str = "audit.md") -> dict[str, Any]:
    """Verdict, sentence, worst contact and the per-source comparison on its body part."""
    overall = audit.get("overall") or {}
    events = list(audit.get("events") or [])
    event = worst_event(events)
    sources: Mapping[str, Any] = metrics.get("sources") or {}
    part = str(event["body_part"]) if event else None
    if part is None:
        w = (sources.get("recorded") or {}).get("worst_contact")
        part = str(w["body_part"]) if isinstance(w, Mapping) else None
    duration = (metrics.get("input") or {}).get("duration_s")
    rows = [_row(name, s, part, duration) for name, s in sources.items() if isinstance(s, Mapping)]
    verdict = str(overall.get("verdict", "INCONCLUSIVE"))
    counts = dict(overall.get("counts") or {})
    worst: dict[str, Any] | None = None
    if event is not None:
        force = event.get("force") or {}
        impact = event.get("impact") or {}
        rec = next((r for r in rows if r["source"] == "recorded"), {})
        worst = {
            "event_id": event.get("id"),
            "verdict": event.get("verdict"),
            "pair": event.get("onset_pair"),
            "body_part": event.get("body_part"),
            "body_region": event.get("body_region"),
            "robot_link": event.get("robot_link"),
            "start_s": event.get("start_s"),
            "classification": (event.get("classification") or {}).get("kind"),
            "peak_force_n": force.get("peak_n"),
            "force_kind": force.get("kind"),
            "force_kind_meaning": FORCE_KINDS.get(str(force.get("kind")), ""),
            "force_limit_n": force.get("limit_n"),
            "f_qs_n": rec.get("f_qs_n"),
            "f_t_n": rec.get("f_t_n"),
            "impact_speed_mps": impact.get("v_rel_mps", rec.get("impact_speed_mps")),
            "impact_speed_source": "audit approach window" if "v_rel_mps" in impact else "contact metrics",
            "energy_j": impact.get("energy_j", rec.get("transferred_energy_j")),
            "energy_limit_j": impact.get("energy_limit_j", rec.get("energy_limit_j")),
            "reasons": [*event.get("reasons", []), *event.get("also_inconclusive", [])],
        }
    return {
        "verdict": verdict,
        "counts": counts,
        "sentence": _sentence(verdict, counts, event, rows, list(overall.get("notes") or [])),
        "audit_link": audit_link,
        "body_part": part,
        "worst": worst,
        "sources": rows,
    }
