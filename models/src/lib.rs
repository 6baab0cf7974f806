//! LLM / VLM backends (see issue: local candle, remote, cassette). Filled by the models work.
