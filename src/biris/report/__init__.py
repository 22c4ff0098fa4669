"""``biris report``: Markdown and self-contained HTML reports read from a results store.

A sweep's section is laid out by the ``Layout`` registered under the name its ``layout``
gives (``register_layout``), and the paper's claims are ``Claim`` rules (``register_claim``);
a layout or a claim of one's own registers the same way before ``build_report``.
"""

import lazy_loader

# imported on first use, so that `biris --help` and argument errors need no JAX
__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "build": ["build_report", "open_source"],
        "claim": ["Claim", "Verdict", "register_claim"],
        "layout": ["Layout", "SectionData", "SweepInfo", "register_layout"],
    },
)
