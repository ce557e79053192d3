"""Where each attempt of a comparison went: one label per attempt record of ``compare.jsonl``.

The paper's criterion says only whether an attempt succeeded; the label says what stood in the way, from the
attempt's own recorded outcome and events (nothing is inferred beyond them):

* ``refused``: no plan (``plan_failed``);
* ``paper success``: in the basket with no hit, slip, damage or mis-capture;
* ``in basket: …``: in the basket but short of the paper's criterion, naming each flaw (``hit``, ``slip``,
  ``damage``, ``mis-capture``);
* ``lost: …``: not in the basket, by the first that applies: ``never held`` (the jaws never held the target:
  it moved away or came off its peduncle before they closed), ``not detached`` (held, the peduncle held too),
  ``dropped`` (came out of the jaws on the way), ``stuck in the jaws`` (still wedged between the open jaws over
  the basket), else ``missed the basket``; `` after a hit`` is added when a neighbour was touched.
"""

from __future__ import annotations


def attempt_label(a: dict) -> str:
    """The label of one attempt record (``compare.jsonl`` ``attempts[]``)."""
    if a.get("outcome") == "plan_failed":
        return "refused"
    if a.get("paper_success"):
        return "paper success"
    ev = a.get("events") or {}
    if a.get("in_basket"):
        flaws = [name for name, present in (("hit", a.get("hits")), ("slip", ev.get("slip")),
                                            ("damage", ev.get("damage") or a.get("neighbour_damage")),
                                            ("mis-capture", a.get("mis_capture"))) if present]
        return "in basket: " + (" + ".join(flaws) or "short of the criterion")
    if a.get("hold_t_s") is None:
        why = "never held"
    elif not a.get("detached"):
        why = "not detached"
    elif ev.get("dropped"):
        why = "dropped"
    elif ev.get("stuck_in_jaws"):
        why = "stuck in the jaws"
    else:
        why = "missed the basket"
    return "lost: " + why + (" after a hit" if a.get("hits") else "")

