"""An experiment's runs: the stages of train and evaluate (experiment), the resume journal
(journal) and the plots (plots)."""
