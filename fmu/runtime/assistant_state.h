/* The assistant's own state beside the variable slots (included by runtime.h): what the policy, the
 * action hold and the baseline's dwell timer carry from one step to the next (assistant.h, generated
 * by ecoassist/deploy/c_model.py). */
#ifndef ECOASSIST_ASSISTANT_STATE_H
#define ECOASSIST_ASSISTANT_STATE_H

#include "assistant.h"

#define MODEL_STATE_FIELDS AsstState asst;

#endif
