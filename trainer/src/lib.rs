//! pucl-trainer.
