"""``biris report``: Markdown and self-contained HTML reports read from a results store."""

import lazy_loader

# imported on first use, so that `biris --help` and argument errors need no JAX
__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "build": ["build_report", "open_source"],
    },
)
