# The simavr harness (build/avrsim) and a small test sketch (build/testsketch.elf) that
# exercises it without the real firmware.   make -C firmware/sim [all|harness|sketch|clean]
BUILD := build
CC ?= gcc
CFLAGS ?= -O2 -g -Wall -Wextra
SIMAVR_CFLAGS := -I/usr/include/simavr -I/usr/include/simavr/parts
SIMAVR_LIBS := -lsimavr -lpthread -lutil -lelf

ARDUINO := /usr/share/arduino/hardware/arduino/avr
CORE := $(ARDUINO)/cores/arduino
SOFTSERIAL := $(ARDUINO)/libraries/SoftwareSerial/src
AVR_CXX := avr-g++
AVR_CC := avr-gcc
AVR_FLAGS := -mmcu=atmega328p -DF_CPU=16000000L -DARDUINO=10819 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR \
  -DDECIMAL_DIG=__DECIMAL_DIG__ -Os -ffunction-sections -fdata-sections \
  -I$(CORE) -I$(ARDUINO)/variants/standard -I$(SOFTSERIAL)
CORE_SRC := hooks.c wiring.c wiring_digital.c wiring_analog.c HardwareSerial.cpp HardwareSerial0.cpp \
  Print.cpp Stream.cpp main.cpp abi.cpp new.cpp
CORE_OBJ := $(addprefix $(BUILD)/core/,$(addsuffix .o,$(CORE_SRC)))

.PHONY: all harness sketch clean
all: harness sketch
harness: $(BUILD)/avrsim
sketch: $(BUILD)/testsketch.elf

$(BUILD)/avrsim: avrsim.c | $(BUILD)
	$(CC) $(CFLAGS) $(SIMAVR_CFLAGS) -o $@ $< $(SIMAVR_LIBS)

$(BUILD)/core/%.c.o: $(CORE)/%.c | $(BUILD)/core
	$(AVR_CC) $(AVR_FLAGS) -std=gnu11 -c -o $@ $<
$(BUILD)/core/%.cpp.o: $(CORE)/%.cpp | $(BUILD)/core
	$(AVR_CXX) $(AVR_FLAGS) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -c -o $@ $<
$(BUILD)/core.a: $(CORE_OBJ)
	avr-gcc-ar rcs $@ $^
$(BUILD)/SoftwareSerial.o: $(SOFTSERIAL)/SoftwareSerial.cpp | $(BUILD)
	$(AVR_CXX) $(AVR_FLAGS) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -c -o $@ $<
$(BUILD)/testsketch.o: testsketch/testsketch.cpp | $(BUILD)
	$(AVR_CXX) $(AVR_FLAGS) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -c -o $@ $<
$(BUILD)/testsketch.elf: $(BUILD)/testsketch.o $(BUILD)/SoftwareSerial.o $(BUILD)/core.a
	$(AVR_CXX) -mmcu=atmega328p -Os -Wl,--gc-sections -o $@ $(BUILD)/testsketch.o $(BUILD)/SoftwareSerial.o $(BUILD)/core.a

$(BUILD) $(BUILD)/core:
	mkdir -p $@
clean:
	rm -rf $(BUILD)
